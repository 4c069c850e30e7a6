"""Sinks: where the live loop's joint commands go.

=========================================== ==============================================================
spec (:func:`parse_sink`)                   sink
=========================================== ==============================================================
``serial:DEVICE[?protocol=P&baud=B]``       :class:`SerialSink` (:mod:`.serial`): the robot's servos
``sim[?seed=N&imu=1&backlash=0]``           :class:`SimSink` (:mod:`.sim`): the MuJoCo physics robot
``file:OUT.npz``                            :class:`FileSink` (:mod:`.recorder`): a motion file
``null``                                    :class:`NullSink` (:mod:`.base`): discards them
=========================================== ==============================================================

:mod:`.base` holds the interface every sink has (:class:`Sink`) and :class:`ThreadedSink`.
"""

from kinemimic.sinks.base import ListSink, NullSink, Sink, ThreadedSink, Writer
from kinemimic.sinks.recorder import FileSink, MotionRecorder
from kinemimic.sinks.serial import SerialSink, calibration_array
from kinemimic.sinks.sim import SimSink
from kinemimic.sinks.spec import SINK_KINDS, close_all, parse_sink, parse_sinks, sink_report

__all__ = [
    "SINK_KINDS",
    "FileSink",
    "ListSink",
    "MotionRecorder",
    "NullSink",
    "SerialSink",
    "SimSink",
    "Sink",
    "ThreadedSink",
    "Writer",
    "calibration_array",
    "close_all",
    "parse_sink",
    "parse_sinks",
    "sink_report",
]
