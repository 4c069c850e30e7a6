"""Servo side of kinemimic: joint angle → servo command mapping, wire protocols and the serial link.

Formats and conventions: docs/protocol.md.
"""

from kinemimic.servo.link import FakeLink, Link, LinkStats, SerialLink
from kinemimic.servo.protocols import (
    PROTOCOL_NAMES,
    DecodedFrame,
    Decoder,
    DynamixelProtocol,
    MaestroProtocol,
    NativeProtocol,
    ServoProtocol,
    Ssc32Protocol,
    crc16_ccitt_false,
    crc16_dynamixel,
    make_protocol,
)
from kinemimic.servo.servomap import ServoMap

__all__ = [
    "PROTOCOL_NAMES",
    "DecodedFrame",
    "Decoder",
    "DynamixelProtocol",
    "FakeLink",
    "Link",
    "LinkStats",
    "MaestroProtocol",
    "NativeProtocol",
    "SerialLink",
    "ServoMap",
    "ServoProtocol",
    "Ssc32Protocol",
    "crc16_ccitt_false",
    "crc16_dynamixel",
    "make_protocol",
]
