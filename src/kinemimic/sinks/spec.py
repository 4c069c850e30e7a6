"""Sink specs: :func:`parse_sink` builds a sink from its ``KIND:TARGET?key=value`` spec.

=========================================== ==============================================================
spec                                        sink
=========================================== ==============================================================
``serial:DEVICE[?OPTIONS]``                 :class:`SerialSink`: the robot's servos over a serial device or
                                            pyserial URL (``/dev/rfcomm0``, ``COM5``, a pty, ``loop://``);
                                            options ``protocol`` (one of :mod:`kinemimic.servo`'s wire
                                            formats, ``native`` by default), ``baud`` (115200), ``backlog``
                                            (frames that may wait for a busy link, 4)
``sim[?seed=N&imu=1&backlash=0]``           :class:`SimSink`: the MuJoCo physics robot, stepped live in its
                                            own thread; reports whether it fell; ``imu=1`` feeds its
                                            simulated IMU back to the balance stage
                                            (:class:`~kinemimic.pipeline.ImuFeedback`)
``file:OUT.npz``                            :class:`FileSink`: the commands recorded as a
                                            :class:`~kinemimic.motion.Motion`, written atomically on close
``foxglove[:PORT]``                          the live Foxglove view (:mod:`kinemimic.ros2.live`)
``null``                                    :class:`~kinemimic.sinks.NullSink`: discards them
=========================================== ==============================================================

Every sink has the interface of :class:`kinemimic.sinks.Sink`; a serial device that cannot be opened yet is
not an error (the sink retries in the background), and only the serial sink applies calibration offsets.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from numpy.typing import ArrayLike

from kinemimic import specs
from kinemimic.calibration import Calibration
from kinemimic.errors import ConfigError
from kinemimic.robot.model import RobotModel
from kinemimic.servo import PROTOCOL_NAMES
from kinemimic.sinks.base import NullSink
from kinemimic.sinks.recorder import FileSink
from kinemimic.sinks.serial import DEFAULT_BACKLOG, DEFAULT_BAUD, SerialSink
from kinemimic.sinks.sim import SimSink
from kinemimic.timing import Clock

__all__ = ["SINK_KINDS", "close_all", "parse_sink", "parse_sinks", "sink_report"]

log = logging.getLogger(__name__)

SINK_KINDS = ("serial", "sim", "file", "null")
_OPTIONS: dict[str, tuple[str, ...]] = {
    "serial": ("protocol", "baud", "backlog"),
    "sim": ("seed", "imu", "backlash"),
    "file": (),
    "null": (),
}
_USAGE = "serial:DEVICE[?protocol=P&baud=B], sim[?seed=N&imu=1&backlash=0], file:OUT.npz, foxglove[:PORT] or null"


def _split(spec: str) -> tuple[str, str, dict[str, str]]:
    text = spec.strip()
    kind, sep, rest = text.partition(":")
    kind = kind.strip().lower()
    if not sep and "?" in kind:  # "sim?seed=1"
        kind, _, query = kind.partition("?")
        target = ""
    else:
        target, _, query = rest.partition("?")
    if kind not in SINK_KINDS:
        raise ConfigError(f"sink {spec!r}: unknown kind {kind!r}; expected {_USAGE}")
    options = specs.options("sink", spec, kind, query, _OPTIONS[kind])
    return kind, target.strip(), options


def _int(spec: str, key: str, value: str, minimum: int) -> int:
    return int(specs.number("sink", spec, key, value, int, minimum=minimum))


def _flag(spec: str, key: str, value: str) -> bool:
    return specs.flag("sink", spec, key, value)


def parse_sink(
    spec: str,
    robot: RobotModel,
    calibration: Calibration | ArrayLike | None = None,
    clock: Clock | None = None,
    *,
    rate_hz: float = 50.0,
) -> Any:
    """A sink from its spec (see the module docstring), for ``robot``; ``calibration`` is applied by serial
    sinks only; ``clock`` stamps write times (the runtime's); ``rate_hz`` is the command rate (the physics
    step and a recorded motion's fps).

    A malformed spec raises a one-line :class:`ConfigError` naming it (an unknown protocol lists the valid
    ones). A serial device that cannot be opened yet is not an error: the sink retries in the background.
    """
    if spec.strip().partition(":")[0].lower() == "foxglove":  # the live Foxglove view: kinemimic.ros2.live
        from kinemimic.ros2.live import make_sink

        return make_sink(spec, spec.strip().partition(":")[2].strip(), robot, clock)
    kind, target, opt = _split(spec)
    if kind == "serial":
        if not target:
            raise ConfigError(
                f"sink {spec!r}: serial: needs a device (serial:/dev/ttyUSB0, serial:COM5, serial:loop://)"
            )
        name = opt.get("protocol", "native").strip().lower()
        if name not in PROTOCOL_NAMES:
            raise ConfigError(f"sink {spec!r}: unknown protocol {name!r}; choose one of {', '.join(PROTOCOL_NAMES)}")
        baud = _int(spec, "baud", opt.get("baud", str(DEFAULT_BAUD)), 1)
        backlog = _int(spec, "backlog", opt.get("backlog", str(DEFAULT_BACKLOG)), 0)
        return SerialSink(target, robot, name, baud, calibration=calibration, clock=clock, max_backlog=backlog)
    if target and kind in ("sim", "null"):
        raise ConfigError(f"sink {spec!r}: {kind} takes no target (write {kind} or {kind}?option=value)")
    if kind == "sim":
        return SimSink(
            robot,
            rate_hz=rate_hz,
            seed=_int(spec, "seed", opt.get("seed", "0"), 0),
            backlash=_flag(spec, "backlash", opt.get("backlash", "1")),
            imu=_flag(spec, "imu", opt.get("imu", "0")),
        )
    if kind == "file":
        if not target:
            raise ConfigError(f"sink {spec!r}: file: needs an output path (file:OUT.npz)")
        path = Path(target).expanduser()
        if path.suffix.lower() != ".npz":
            raise ConfigError(f"sink {spec!r}: file: the motion file must end in .npz")
        if path.is_dir():
            raise ConfigError(f"sink {spec!r}: {path} is a directory")
        return FileSink(path, robot, rate_hz)
    return NullSink(clock)


def sink_report(sink: Any) -> dict[str, Any]:
    """``sink.report()`` when it has one, else its kind and write count."""
    report = getattr(sink, "report", None)
    if callable(report):
        return report()
    if isinstance(sink, NullSink):
        return {"sink": "null", "commands": sink.write_log.writes}
    return {"sink": type(sink).__name__}


def close_all(sinks: Sequence[Any]) -> None:
    """Close every sink, logging (not raising) failures: for cleanup when a run could not start."""
    for sink in sinks:
        try:
            sink.close()
        except Exception:
            log.exception("closing sink %r failed", sink)


def parse_sinks(
    specs: Sequence[str],
    robot: RobotModel,
    calibration: Calibration | ArrayLike | None = None,
    clock: Clock | None = None,
    mode: str = "show",
    source: str = "",
    warn: Callable[[str], None] | None = None,
) -> list[Any]:
    """The sinks of ``specs`` (:func:`parse_sink`); a file sink's motion is labelled with ``mode`` and
    ``source``; a serial device that is not open yet is passed to ``warn`` (it retries in the background). On a
    bad spec the sinks already made are closed before the error propagates."""
    sinks: list[Any] = []
    try:
        for spec in specs:
            sink = parse_sink(spec, robot, calibration, clock)
            if isinstance(sink, FileSink):
                sink.mode, sink.source = mode, source
            if isinstance(sink, SerialSink) and not sink.connected and warn is not None:
                err = sink.link.stats().last_error or "not open"
                warn(f"kinemimic: serial {sink.device}: {err}; retrying in the background")
            sinks.append(sink)
    except BaseException:
        close_all(sinks)
        raise
    return sinks
