"""Live imitation: the 50 Hz loop, operator selection, commands, the watchdog and their statistics.

Build a :class:`Runtime` from a pipeline, a live source (:func:`kinemimic.sources.live.parse_source`) and
sinks, then :meth:`Runtime.run`::

    from kinemimic.pipeline import Pipeline
    from kinemimic.robot import RobotModel
    from kinemimic.runtime import KeyboardCommands, NullSink, Runtime, RuntimeSettings
    from kinemimic.sources.live import parse_source

    rt = Runtime(Pipeline(RobotModel.load("mbot")), parse_source("udp:127.0.0.1:5005"), [NullSink()],
                 settings=RuntimeSettings(skeleton="interpolate"))
    keys = KeyboardCommands.for_stdin(rt.commands)  # s g o n m v on a terminal; None otherwise
    if keys:
        keys.start()
    result = rt.run(duration_s=60.0)  # ends in the robot's safe standing pose
    print(result.reason, rt.stats()["jitter_ms"])

The operator is whoever raises a hand for 0.5 s (``OperatorSettings(policy="first")`` for a single-person
recording that never does).
"""

from kinemimic.runtime.commands import COMMANDS, KEY_BINDINGS, ControlState, KeyboardCommands, apply_command
from kinemimic.runtime.loop import RunResult, Runtime, RuntimeSettings
from kinemimic.runtime.stats import LoopStats
from kinemimic.runtime.watchdog import Blend, Ramp, Watchdog, WatchdogState
from kinemimic.sinks.base import ListSink, NullSink, Sink, ThreadedSink, Writer
from kinemimic.sources.operator import (
    OperatorEvent,
    OperatorSelector,
    OperatorSettings,
    OperatorTime,
    hand_raised,
    operator_time,
)
from kinemimic.timing import Clock, FakeClock, MonotonicClock, WriteLog, summary_ms

__all__ = [
    "COMMANDS",
    "KEY_BINDINGS",
    "Blend",
    "Clock",
    "ControlState",
    "FakeClock",
    "KeyboardCommands",
    "ListSink",
    "LoopStats",
    "MonotonicClock",
    "NullSink",
    "OperatorEvent",
    "OperatorSelector",
    "OperatorSettings",
    "OperatorTime",
    "Ramp",
    "RunResult",
    "Runtime",
    "RuntimeSettings",
    "Sink",
    "ThreadedSink",
    "Watchdog",
    "WatchdogState",
    "WriteLog",
    "Writer",
    "apply_command",
    "hand_raised",
    "operator_time",
    "summary_ms",
]
