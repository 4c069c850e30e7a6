"""Servo map, wire protocols and calibration files: byte-exact frames against the published formats."""

from __future__ import annotations

import math
import os
import select
import struct
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from kinemimic.calibration import Calibration
from kinemimic.errors import ConfigError, InputFormatError
from kinemimic.servo import (
    DynamixelProtocol,
    MaestroProtocol,
    NativeProtocol,
    ServoMap,
    Ssc32Protocol,
    crc16_ccitt_false,
    crc16_dynamixel,
    make_protocol,
)
from kinemimic.servo.protocols import dxl_packet, dxl_stuff, dxl_sync_write, dxl_unstuff

DEG = math.pi / 180.0

# ---------------------------------------------------------------------------------------------- helpers


def crc_ccitt_bitwise(data: bytes) -> int:
    """Reference CRC-16/CCITT-FALSE, bit by bit from its definition (poly 0x1021, init 0xFFFF)."""
    crc = 0xFFFF
    for b in data:
        crc ^= b << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def crc_8005_bitwise(data: bytes) -> int:
    """Reference CRC-16 with poly 0x8005, init 0, unreflected (the Robotis e-manual's CRC), bit by bit."""
    crc = 0
    for b in data:
        crc ^= b << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def pwm_map(ids=(0, 1, 2), signs=(1, -1, 1)) -> ServoMap:
    return ServoMap.from_profile(
        [
            {"name": f"j{i}", "servo": {"id": sid, "sign": sg}}
            for i, (sid, sg) in enumerate(zip(ids, signs, strict=True))
        ]
    )


def dxl_map(ids=(1, 2, 3)) -> ServoMap:
    return ServoMap.from_profile(
        [{"name": f"j{i}", "servo": {"id": sid, "ticks": [0, 4095]}} for i, sid in enumerate(ids)]
    )


def merged(frames, n: int) -> np.ndarray:
    q = np.full(n, np.nan)
    for f in frames:
        q = f.update(q)
    return q


PROTOCOLS = [NativeProtocol(), Ssc32Protocol(time_ms=20), MaestroProtocol(), DynamixelProtocol()]


# ---------------------------------------------------------------------------------------------- CRCs


def test_crc_check_values():
    assert crc16_ccitt_false(b"123456789") == 0x29B1
    assert crc_ccitt_bitwise(b"123456789") == 0x29B1
    assert crc16_dynamixel(b"123456789") == 0xFEE8  # CRC-16/BUYPASS check value
    assert crc_8005_bitwise(b"123456789") == 0xFEE8


@given(st.binary(max_size=64))
def test_crc_table_implementations_match_bitwise(data):
    assert crc16_ccitt_false(data) == crc_ccitt_bitwise(data)
    assert crc16_dynamixel(data) == crc_8005_bitwise(data)


# ---------------------------------------------------------------------------------------------- servo map


def test_servo_map_defaults_and_formulas():
    m = ServoMap.from_profile([{"name": "a"}, {"name": "b", "servo": {"sign": -1, "offset_deg": 10}}])
    assert m.ids.tolist() == [0, 1]
    assert m.sign.tolist() == [1.0, -1.0]
    np.testing.assert_allclose(np.degrees(m.travel_min_rad), [-90, -90])
    np.testing.assert_allclose(m.pulse_min_us, [500, 500])
    np.testing.assert_allclose(m.pulse_max_us, [2500, 2500])
    assert m.tick_min.tolist() == [0, 0] and m.tick_max.tolist() == [4095, 4095]
    q = np.radians([30.0, 20.0])
    calib = np.radians([1.0, 2.0])
    # a = sign * (q + c) + offset
    np.testing.assert_allclose(np.degrees(m.to_servo_angle(q, calib)), [31.0, -22.0 + 10.0])
    # 500 + (a + 90) / 180 * 2000
    assert m.to_pulses_us(q, calib).tolist() == [round(500 + 121 / 180 * 2000), round(500 + 78 / 180 * 2000)]
    # inverse
    np.testing.assert_allclose(m.from_pulses_us(m.pulse_width_us(q, calib), calib), q, atol=1e-12)
    for arr in (m.ids, m.sign, m.offset_rad, m.joint_names):
        assert not arr.flags.writeable


def test_servo_map_ticks_default_travel_is_full_turn():
    m = dxl_map()
    np.testing.assert_allclose(np.degrees(m.travel_min_rad), -180.0)
    np.testing.assert_allclose(np.degrees(m.travel_max_rad), 180.0)
    assert m.to_ticks(np.radians([0.0, 90.0, -90.0])).tolist() == [2048, 3071, 1024]
    assert m.to_ticks(np.radians([-200.0, 200.0, 0.0])).tolist() == [0, 4095, 2048]


def test_servo_map_clamps_and_vectorises():
    m = pwm_map()
    q = np.radians([[0.0, 0.0, 0.0], [120.0, 120.0, -120.0]])  # (2, 3): second pose beyond the travel
    p = m.to_pulses_us(q)
    assert p.shape == (2, 3)
    assert p.tolist() == [[1500, 1500, 1500], [2500, 500, 500]]
    np.testing.assert_allclose(np.degrees(m.clamped_servo_angle(q[1])), [90, -90, -90])
    with pytest.raises(ValueError, match="shape"):
        m.to_pulses_us(np.zeros(4))
    with pytest.raises(ValueError, match="finite"):
        m.to_pulses_us([0.0, np.nan, 0.0])


def test_servo_map_from_the_mbot_profile():
    import tomllib
    from importlib.resources import files

    profile = files("kinemimic") / "robots" / "mbot" / "profile.toml"
    if not profile.is_file():
        pytest.skip("no M-bot profile in this checkout")
    joints = tomllib.loads(profile.read_text(encoding="utf-8"))["joints"]
    m = ServoMap.from_profile(joints)
    assert m.n == len(joints) and m.joint_names.tolist() == [j["name"] for j in joints]
    frame = NativeProtocol().encode(np.zeros(m.n), m)
    assert len(frame) == 9 + 2 * m.n
    (f,) = NativeProtocol().decoder(m).feed(frame)
    np.testing.assert_allclose(f.q_rad, 0.0, atol=1e-4)


@pytest.mark.parametrize(
    ("joints", "match"),
    [
        ([{"name": "a", "servo": {"id": 1}}, {"name": "b"}], "every joint or for none"),
        ([{"name": "a", "servo": {"id": 1}}, {"name": "b", "servo": {"id": 1}}], "unique"),
        ([{"name": "a", "servo": {"sign": 2}}], "sign"),
        ([{"name": "a", "servo": {"travel_deg": [10, 10]}}], "empty"),
        ([{"name": "a", "servo": {"pulse_us": [500]}}], r"\[lo, hi\]"),
        ([{"name": "a", "servo": {"ticks": [0.5, 10]}}], "integers"),
        ([{"name": "a", "servo": {"offset": 3}}], "unknown servo key"),
        ([{"name": "a", "servo": {"offset_deg": "x"}}], "finite number"),
        ([{"servo": {}}], "name"),
        ([{"name": "a"}, {"name": "a"}], "unique"),
    ],
)
def test_servo_map_bad_profiles(joints, match):
    with pytest.raises(ConfigError, match=match):
        ServoMap.from_profile(joints)


# ---------------------------------------------------------------------------------------------- native


def test_native_frame_byte_exact():
    # Servo angles: j0 = 0°, j1 = -(45°) = -45°, j2 = -90° → 0, -4500, -9000 in 0.01°.
    m = pwm_map()
    frame = NativeProtocol().encode(np.radians([0.0, 45.0, -90.0]), m, seq=0x0102)
    body = bytes([0x01, 0x02, 0x01, 0x03, 0x00, 0x00, 0x6C, 0xEE, 0xD8, 0xDC, 0x00])
    crc = crc_ccitt_bitwise(body)
    assert frame == bytes([0xAA, 0x55]) + body + bytes([crc & 0xFF, crc >> 8])
    assert len(frame) == 9 + 2 * 3


def test_native_frame_orders_by_servo_id_and_applies_calibration():
    m = ServoMap.from_profile([{"name": "a", "servo": {"id": 7}}, {"name": "b", "servo": {"id": 2, "offset_deg": 1.5}}])
    frame = NativeProtocol(flags=1).encode(np.radians([10.0, 20.0]), m, np.radians([0.5, -0.25]), seq=65537)
    seq, n = struct.unpack_from("<HB", frame, 3)
    assert (seq, n) == (1, 2)  # seq wraps modulo 2**16
    # slot 0 = id 2 (b): 20 - 0.25 + 1.5 = 21.25°; slot 1 = id 7 (a): 10.5°
    assert struct.unpack_from("<2h", frame, 6) == (2125, 1050)
    assert frame[10] == 1
    (f,) = NativeProtocol().decoder(m, np.radians([0.5, -0.25])).feed(frame)
    np.testing.assert_allclose(np.degrees(f.q_rad), [10.0, 20.0], atol=1e-9)
    assert f.flags == 1 and f.seq == 1 and f.ids.tolist() == [2, 7]


# ---------------------------------------------------------------------------------------------- SSC-32


def test_ssc32_group_move_byte_exact():
    m = pwm_map()
    q = np.radians([0.0, 45.0, -90.0])
    assert Ssc32Protocol(time_ms=20).encode(q, m) == b"#0P1500#1P1000#2P500T20\r"
    assert Ssc32Protocol().encode(q, m) == b"#0P1500#1P1000#2P500\r"


def test_ssc32_decodes_manual_examples():
    m = ServoMap.from_profile(
        [
            {"name": "a", "servo": {"id": 5}},
            {"name": "b", "servo": {"id": 10}},
            {"name": "c", "servo": {"id": 2}},
        ]
    )
    dec = Ssc32Protocol().decoder(m)
    # SSC-32U user guide, "Command Group" examples; spaces are ignored by the board.
    f1, f2 = dec.feed(b"#5 P1600 #10 P750 T2500\r#5 P1600 #17 P750 S500 #2 P2250 T2000\r")
    assert f1.ids.tolist() == [5, 10] and f1.values.tolist() == [1600, 750] and f1.time_ms == 2500
    assert np.isnan(f1.q_rad[2])
    assert f2.ids.tolist() == [5, 17, 2] and f2.time_ms == 2000  # channel 17 is not in the map: ignored
    np.testing.assert_allclose(np.degrees(f2.q_rad), [9.0, np.nan, 67.5])
    assert dec.bad_frames == 0


# ---------------------------------------------------------------------------------------------- Maestro


def test_maestro_set_multiple_targets_byte_exact():
    m = pwm_map()
    q = np.radians([0.0, 45.0, -90.0])  # 1500, 1000, 500 µs = 6000, 4000, 2000 quarter-µs
    # 6000 = 46*128 + 112 → 0x70 0x2E; 4000 = 31*128 + 32 → 0x20 0x1F; 2000 = 15*128 + 80 → 0x50 0x0F
    assert MaestroProtocol().encode(q, m) == bytes([0x9F, 3, 0, 0x70, 0x2E, 0x20, 0x1F, 0x50, 0x0F])
    assert MaestroProtocol(multiple_targets=False).encode(q, m) == bytes(
        [0x84, 0, 0x70, 0x2E, 0x84, 1, 0x20, 0x1F, 0x84, 2, 0x50, 0x0F]
    )


def test_maestro_non_contiguous_channels_split_into_commands():
    m = pwm_map(ids=(5, 1, 2), signs=(1, 1, -1))  # joint order differs from channel order
    q = np.radians([-90.0, 0.0, 45.0])  # ch5: 500 µs, ch1: 1500 µs, ch2: 1000 µs (sign -1)
    assert MaestroProtocol().encode(q, m) == bytes([0x9F, 2, 1, 0x70, 0x2E, 0x20, 0x1F] + [0x84, 5, 0x50, 0x0F])
    frames = MaestroProtocol().decoder(m).feed(MaestroProtocol().encode(q, m))
    assert len(frames) == 2
    np.testing.assert_allclose(np.degrees(merged(frames, 3)), [-90.0, 0.0, 45.0], atol=1e-9)


def test_maestro_published_examples():
    # Pololu Maestro user's guide: "0x84, 0x02, 0x70, 0x2E" sets channel 2 to 1500 µs, and
    # "0x9F, 0x02, 0x03, 0x00, 0x00, 0x70, 0x2E" sets channel 3 to 0 (off) and channel 4 to 6000.
    single = ServoMap.from_profile([{"name": "a", "servo": {"id": 2}}])
    assert MaestroProtocol().encode([0.0], single) == bytes([0x84, 0x02, 0x70, 0x2E])
    two = ServoMap.from_profile(
        [{"name": "a", "servo": {"id": 3, "pulse_us": [0, 3000]}}, {"name": "b", "servo": {"id": 4}}]
    )
    example = bytes([0x9F, 0x02, 0x03, 0x00, 0x00, 0x70, 0x2E])
    assert MaestroProtocol().encode(np.radians([-90.0, 0.0]), two) == example
    (f,) = MaestroProtocol().decoder(two).feed(example)
    assert f.ids.tolist() == [3, 4] and f.values.tolist() == [0, 6000]


def test_maestro_truncated_command_is_bad_frame_and_resyncs():
    m = pwm_map()
    good = MaestroProtocol().encode(np.zeros(3), m)
    dec = MaestroProtocol().decoder(m)
    frames = dec.feed(good[:-2] + good + b"\x84\x00" + good)
    assert len(frames) == 2
    assert dec.bad_frames == 2


# ---------------------------------------------------------------------------------------------- Dynamixel


def test_dynamixel_sync_write_byte_exact():
    m = dxl_map()
    packet = DynamixelProtocol().encode(np.radians([0.0, 90.0, -90.0]), m)  # ticks 2048, 3071, 1024
    body = bytes(
        [0xFE, 0x16, 0x00, 0x83, 0x74, 0x00, 0x04, 0x00]
        + [0x01, 0x00, 0x08, 0x00, 0x00]
        + [0x02, 0xFF, 0x0B, 0x00, 0x00]
        + [0x03, 0x00, 0x04, 0x00, 0x00]
    )
    head = bytes([0xFF, 0xFF, 0xFD, 0x00])
    crc = crc_8005_bitwise(head + body)
    assert packet == head + body + bytes([crc & 0xFF, crc >> 8])


def test_dynamixel_published_packets():
    # Robotis e-manual, Protocol 2.0: Ping of ID 1, and the Sync Write example (ID 1 → 150, ID 2 → 170).
    assert dxl_packet(1, 0x01, b"") == bytes.fromhex("FF FF FD 00 01 03 00 01 19 4E")
    items = [(1, (150).to_bytes(4, "little")), (2, (170).to_bytes(4, "little"))]
    assert dxl_sync_write(116, 4, items) == bytes.fromhex(
        "FF FF FD 00 FE 11 00 83 74 00 04 00 01 96 00 00 00 02 AA 00 00 00 82 87"
    )


def test_dynamixel_byte_stuffing():
    assert dxl_stuff(b"\x01\xff\xff\xfd\x02") == b"\x01\xff\xff\xfd\xfd\x02"
    assert dxl_stuff(b"\xff\xff\xff\xfd") == b"\xff\xff\xff\xfd\xfd"
    assert dxl_unstuff(dxl_stuff(b"\xff\xff\xfd\xff\xff\xfd")) == b"\xff\xff\xfd\xff\xff\xfd"
    packet = dxl_sync_write(116, 4, [(1, b"\xff\xff\xfd\x00")])
    assert packet[7:][:10] == b"\x83\x74\x00\x04\x00\x01\xff\xff\xfd\xfd"
    assert struct.unpack_from("<H", packet, 5)[0] == 1 + 4 + 6 + 2  # LEN counts the stuffed byte


# ---------------------------------------------------------------------------------------------- dynamixel-sdk


def _read_fd(fd: int, nbytes: int, timeout: float = 5.0) -> bytes:
    out = b""
    deadline = time.monotonic() + timeout
    while len(out) < nbytes and time.monotonic() < deadline:
        r, _, _ = select.select([fd], [], [], 0.05)
        if r:
            out += os.read(fd, 4096)
    return out


def _sdk_sync_write(targets: list[tuple[int, int]]) -> bytes:
    """The bytes dynamixel-sdk's GroupSyncWrite puts on a (pseudo-terminal) port for Goal Position targets."""
    sdk = pytest.importorskip("dynamixel_sdk")
    master, slave = os.openpty()
    try:
        port = sdk.PortHandler(os.ttyname(slave))
        assert port.openPort()
        try:
            group = sdk.GroupSyncWrite(port, sdk.PacketHandler(2.0), 116, 4)
            for dxl_id, value in targets:
                assert group.addParam(dxl_id, list((value & 0xFFFFFFFF).to_bytes(4, "little")))
            assert group.txPacket() == sdk.COMM_SUCCESS
            expected_len = 14 + 5 * len(targets) + 8  # generous upper bound incl. stuffing
            data = _read_fd(master, 14 + 5 * len(targets))
            data += _read_fd(master, expected_len, timeout=0.05)
            return data
        finally:
            port.closePort()
    finally:
        os.close(master)
        os.close(slave)


def test_dynamixel_matches_dynamixel_sdk():
    m = dxl_map(ids=(1, 2, 3, 11))
    q = np.radians([0.0, 90.0, -90.0, 33.3])
    ours = DynamixelProtocol().encode(q, m)
    sdk_bytes = _sdk_sync_write(list(zip(m.ids.tolist(), m.to_ticks(q).tolist(), strict=True)))
    assert ours == sdk_bytes
    (f,) = DynamixelProtocol().decoder(m).feed(sdk_bytes)
    np.testing.assert_allclose(f.q_rad, q, atol=m.tick_resolution_rad().max())


def _sdk_built_packet(dxl_id: int, instruction: int, params: bytes) -> bytes:
    """The packet dynamixel-sdk's Protocol 2.0 txPacket builds: addStuffing, header, then updateCRC.

    (Its txPacket discards addStuffing's result when stuffing lengthens the packet, so on the wire the
    SDK 4.1 sends such a packet unstuffed with the old length: we compare against the intended packet.)
    """
    sdk = pytest.importorskip("dynamixel_sdk")
    ph = sdk.PacketHandler(2.0)
    length = len(params) + 3
    tx = [0, 0, 0, 0, dxl_id, length & 0xFF, length >> 8, instruction, *params, 0, 0]
    tx = ph.addStuffing(tx)
    total = (tx[5] | tx[6] << 8) + 7
    tx[0:4] = [0xFF, 0xFF, 0xFD, 0x00]
    crc = ph.updateCRC(0, tx, total - 2)
    tx[total - 2 : total] = [crc & 0xFF, crc >> 8]
    return bytes(tx[:total])


def test_dynamixel_stuffing_matches_dynamixel_sdk():
    # A goal position whose bytes are FF FF FD 00 (16646143) forces byte stuffing; the map allows it.
    m = ServoMap.from_profile(
        [
            {"name": "a", "servo": {"id": 1, "ticks": [0, 2 * 16646143]}},
            {"name": "b", "servo": {"id": 2, "ticks": [0, 4095]}},
        ]
    )
    q = np.zeros(2)
    assert m.to_ticks(q).tolist() == [16646143, 2048]
    ours = DynamixelProtocol().encode(q, m)
    assert b"\xff\xff\xfd\xfd" in ours
    params = bytes.fromhex("74 00 04 00 01 FF FF FD 00 02 00 08 00 00")
    assert ours == _sdk_built_packet(0xFE, 0x83, params)
    (f,) = DynamixelProtocol().decoder(m).feed(ours)
    assert f.values.tolist() == [16646143, 2048]


@settings(max_examples=200)
@given(
    dxl_id=st.integers(0, 0xFE),
    instruction=st.sampled_from([0x01, 0x02, 0x03, 0x83, 0x93]),
    params=st.lists(st.sampled_from([0x00, 0x01, 0xFD, 0xFF]) | st.integers(0, 255), max_size=24).map(bytes),
)
def test_dxl_packet_matches_dynamixel_sdk_builder(dxl_id, instruction, params):
    assert dxl_packet(dxl_id, instruction, params) == _sdk_built_packet(dxl_id, instruction, params)


# ---------------------------------------------------------------------------------------------- all protocols


def _tolerance(proto, m: ServoMap) -> float:
    if proto.name == "native":
        return 0.005 * DEG + 1e-12
    if proto.name == "maestro":
        return float(m.pulse_resolution_rad().max()) / 8 + 1e-12
    if proto.name == "dynamixel":
        return float(m.tick_resolution_rad().max()) / 2 + 1e-12
    return float(m.pulse_resolution_rad().max()) / 2 + 1e-12


def _map_for(proto) -> ServoMap:
    return dxl_map(ids=(1, 2, 4)) if proto.name == "dynamixel" else pwm_map(ids=(0, 1, 3))


poses = st.lists(st.floats(-85.0, 85.0), min_size=3, max_size=3).map(lambda v: np.radians(np.array(v)))


@pytest.mark.parametrize("proto", PROTOCOLS, ids=lambda p: p.name)
@given(q=poses, seq=st.integers(0, 70000))
def test_decode_encode_round_trip(proto, q, seq):
    m = _map_for(proto)
    calib = np.radians([1.0, -2.0, 0.5])
    frames = proto.decoder(m, calib).feed(proto.encode(q, m, calib, seq=seq))
    np.testing.assert_allclose(merged(frames, 3), q, atol=_tolerance(proto, m), rtol=0)
    if proto.name == "native":
        assert frames[0].seq == seq % 65536


@pytest.mark.parametrize("proto", PROTOCOLS, ids=lambda p: p.name)
def test_byte_by_byte_feeding(proto):
    m = _map_for(proto)
    q = np.radians([10.0, -20.0, 30.0])
    stream = proto.encode(q, m) * 3
    dec = proto.decoder(m)
    frames = [f for b in stream for f in dec.feed(bytes([b]))]
    assert len(frames) == 3 * (2 if proto.name == "maestro" else 1)
    np.testing.assert_allclose(merged(frames, 3), q, atol=_tolerance(proto, m))


@pytest.mark.parametrize("proto", [NativeProtocol(), DynamixelProtocol()], ids=lambda p: p.name)
def test_crc_corruption_counted_and_stream_resynchronised(proto):
    m = _map_for(proto)
    poses_ = [np.radians([10.0 * k, -5.0 * k, 3.0 * k]) for k in range(5)]
    frames = [proto.encode(q, m, seq=k) for k, q in enumerate(poses_)]
    bad = bytearray(frames[2])
    bad[-4] ^= 0x01  # a position byte: header, length and count stay plausible
    dec = proto.decoder(m)
    out = dec.feed(b"".join(frames[:2]) + bytes(bad) + b"".join(frames[3:]))
    assert dec.crc_errors == 1
    assert len(out) == 4
    for f, k in zip(out, [0, 1, 3, 4], strict=True):
        np.testing.assert_allclose(f.q_rad, poses_[k], atol=_tolerance(proto, m))
    if proto.name == "native":
        assert [f.seq for f in out] == [0, 1, 3, 4]


def test_native_bad_joint_count_is_bad_frame():
    m = pwm_map()
    other = NativeProtocol().encode(np.zeros(2), pwm_map(ids=(0, 1), signs=(1, 1)))
    good = NativeProtocol().encode(np.zeros(3), m)
    dec = NativeProtocol().decoder(m)
    assert len(dec.feed(other + good)) == 1
    assert dec.bad_frames == 1 and dec.crc_errors == 0


def test_ssc32_garbage_line_is_bad_frame():
    m = pwm_map()
    good = Ssc32Protocol().encode(np.zeros(3), m)
    dec = Ssc32Protocol().decoder(m)
    out = dec.feed(b"hello\r" + b"xx" + good + b"#1P\r" + good)
    assert len(out) == 2
    assert dec.bad_frames == 3  # "hello", the "xx" prefix, "#1P"


def _junk_for(proto) -> st.SearchStrategy[bytes]:
    """Arbitrary bytes; for the checksum-free protocols, without the bytes that start a command."""
    if proto.name == "ssc32":
        return st.binary(max_size=100).map(lambda b: b.replace(b"#", b""))
    if proto.name == "maestro":
        return st.binary(max_size=100).map(lambda b: b.replace(b"\x84", b"").replace(b"\x9f", b""))
    return st.binary(max_size=100)


@pytest.mark.parametrize("proto", PROTOCOLS, ids=lambda p: p.name)
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_fuzzed_junk_between_frames(proto, data):
    m = _map_for(proto)
    k = data.draw(st.integers(1, 5))
    qs = [data.draw(poses) for _ in range(k)]
    junk = [data.draw(_junk_for(proto)) for _ in range(k)]
    stream = b"".join(j + proto.encode(q, m, seq=i) for i, (j, q) in enumerate(zip(junk, qs, strict=True)))
    chunk = data.draw(st.integers(1, 64))
    dec = proto.decoder(m)
    out = []
    for i in range(0, len(stream), chunk):
        out += dec.feed(stream[i : i + chunk])
    out += dec.feed(b"\x00" * dec.max_frame_bytes)  # flushes a bogus header in the last junk
    per_pose = 2 if proto.name == "maestro" else 1  # ids (0, 1, 3): one 0x9F run and one 0x84
    assert len(out) == k * per_pose
    for i, q in enumerate(qs):
        got = merged(out[i * per_pose : (i + 1) * per_pose], 3)
        np.testing.assert_allclose(got, q, atol=_tolerance(proto, m))


def test_make_protocol():
    assert make_protocol("ssc32", time_ms=20) == Ssc32Protocol(time_ms=20)
    assert make_protocol("native").name == "native"
    with pytest.raises(ConfigError, match="unknown servo protocol"):
        make_protocol("pwm")
    with pytest.raises(ConfigError, match="ssc32"):
        make_protocol("ssc32", speed=3)


def test_protocol_range_checks():
    with pytest.raises(ConfigError, match="0..31"):
        Ssc32Protocol().encode([0.0], ServoMap.from_profile([{"name": "a", "servo": {"id": 32}}]))
    with pytest.raises(ConfigError, match="0..252"):
        DynamixelProtocol().encode([0.0], ServoMap.from_profile([{"name": "a", "servo": {"id": 253}}]))
    with pytest.raises(ConfigError, match="4095"):
        MaestroProtocol().encode([0.0], ServoMap.from_profile([{"name": "a", "servo": {"pulse_us": [4000, 5000]}}]))
    with pytest.raises(ValueError, match="shape"):
        NativeProtocol().encode(np.zeros(2), pwm_map())


# ---------------------------------------------------------------------------------------------- calibration


def test_calibration_round_trip(tmp_path: Path):
    cal = Calibration.from_degrees({"l_hip": 3.5, "r knee": -1.25, 'odd"name': 1e-5}, robot="mbot")
    path = tmp_path / "cal" / "calibration.toml"
    cal.save(path)
    text = path.read_text()
    assert "format_version = 1" in text and "[offsets_deg]" in text and "l_hip = 3.5" in text
    back = Calibration.load(path, joint_names=["l_hip", "r knee", 'odd"name', "other"])
    assert back.robot == "mbot"
    assert back.offsets_rad.keys() == cal.offsets_rad.keys()
    for k, v in cal.offsets_rad.items():
        assert back.offsets_rad[k] == pytest.approx(v, rel=1e-12, abs=1e-15)
    names = ["other", "l_hip", "r knee", 'odd"name']
    np.testing.assert_allclose(back.as_array(names), np.radians([0.0, 3.5, -1.25, 1e-5]))
    assert [p.name for p in path.parent.iterdir()] == ["calibration.toml"]  # no temp file left


def test_calibration_as_array_unknown_joint():
    with pytest.raises(ConfigError, match="unknown joint"):
        Calibration.from_degrees({"x": 1.0}).as_array(["a", "b"])


def test_calibration_feeds_servo_map():
    m = pwm_map()
    cal = Calibration.from_degrees({"j1": 2.0})
    np.testing.assert_allclose(np.degrees(m.to_servo_angle(np.zeros(3), cal.as_array(m.joint_names))), [0.0, -2.0, 0.0])


@pytest.mark.parametrize(
    ("text", "line", "match"),
    [
        ("format_version = 1\n[offsets_deg]\na = 1.0\nzz = 2.0\n", 4, "unknown joint 'zz'"),
        ('format_version = 1\n\n[offsets_deg]\na = "three"\n', 4, "finite number"),
        ("format_version = 1\n[offsets_deg]\na = true\n", 3, "finite number"),
        ("format_version = 1\n[offsets_deg]\na = inf\n", 3, "finite number"),
        ("format_version = 2\n[offsets_deg]\n", 1, "format_version"),
        ("[offsets_deg]\na = 1\n", None, "format_version"),
        ("format_version = 1\nextra = 3\n", 2, "unknown key 'extra'"),
        ("format_version = 1\noffsets_deg = 3\n", 2, "must be a table"),
        ("format_version = 1\n[offsets_deg]\na = = 1\n", 3, "not valid TOML"),
    ],
)
def test_calibration_bad_files(tmp_path: Path, text, line, match):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(InputFormatError, match=match) as info:
        Calibration.load(path, joint_names=["a", "b"])
    assert info.value.line == line
    assert info.value.path == str(path)


def test_calibration_missing_file(tmp_path: Path):
    with pytest.raises(InputFormatError) as info:
        Calibration.load(tmp_path / "nope.toml")
    assert info.value.line is None
