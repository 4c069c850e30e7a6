"""Sinks: where the live loop's joint commands go, and :func:`parse_sink`, which builds one from its spec.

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
                                            simulated IMU back to the balance stage (:class:`ImuFeedback`)
``file:OUT.npz``                            :class:`FileSink`: the commands recorded as a
                                            :class:`~kinemimic.motion.Motion`, written atomically on close
``null``                                    :class:`~kinemimic.runtime.NullSink`: discards them
=========================================== ==============================================================

Every sink has the runtime's sink interface: ``send(cmd, t_arrival)`` never blocks the loop, ``close()``
ends it (after the loop's final ramp into the safe pose). The serial sink exposes ``write_log`` (when the
bytes left for the port) so the runtime reports latency from skeleton arrival to bytes written; each sink has
``report()``, a JSON-ready summary of what it did.

Calibration (per-robot servo horn offsets, :class:`~kinemimic.servo.Calibration`) is a fact of one physical
robot, so only the serial sink applies it (``a = sign * (q + c) + offset``, docs/protocol.md): the physics
robot and motion files get the model's angles.
"""

from __future__ import annotations

import logging
import math
import threading
from collections import deque
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kinemimic import specs
from kinemimic.errors import ConfigError, KinemimicError
from kinemimic.imu import GroundTilt, ImuSettings
from kinemimic.motion import JointCommand, Motion
from kinemimic.robot.model import RobotModel
from kinemimic.runtime.clock import Clock, MonotonicClock
from kinemimic.runtime.loop import NullSink
from kinemimic.runtime.stats import WriteLog, summary_ms
from kinemimic.servo import (
    PROTOCOL_NAMES,
    Calibration,
    Link,
    SerialLink,
    ServoMap,
    ServoProtocol,
    make_protocol,
)
from kinemimic.sim.virtual_robot import LivePhysics

__all__ = [
    "SINK_KINDS",
    "FileSink",
    "ImuFeedback",
    "MotionRecorder",
    "SerialSink",
    "SimSink",
    "calibration_array",
    "close_all",
    "parse_sink",
    "sink_report",
]

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]

SINK_KINDS = ("serial", "sim", "file", "null")
_OPTIONS: dict[str, tuple[str, ...]] = {
    "serial": ("protocol", "baud", "backlog"),
    "sim": ("seed", "imu", "backlash"),
    "file": (),
    "null": (),
}
DEFAULT_BAUD = 115200
#: Frames that may wait for a busy link (80 ms at 50 Hz): enough for a late tick's catch-up burst; on a link
#: slower than the command rate it is also the extra lag, so a slow link may want ``backlog=1``.
DEFAULT_BACKLOG = 4
_USAGE = "serial:DEVICE[?protocol=P&baud=B], sim[?seed=N&imu=1&backlash=0], file:OUT.npz, foxglove[:PORT] or null"


def calibration_array(calibration: Calibration | ArrayLike | None, robot: RobotModel) -> FloatArray | None:
    """Calibration offsets (n,) rad in the robot's joint order, from a :class:`Calibration` or an array."""
    if calibration is None:
        return None
    if isinstance(calibration, Calibration):
        if calibration.robot is not None and calibration.robot != robot.name:
            log.warning("calibration is for robot %r, used on %r", calibration.robot, robot.name)
        return calibration.as_array(robot.joint_names)
    a = np.asarray(calibration, dtype=np.float64)
    if a.shape != (robot.n,) or not np.all(np.isfinite(a)):
        raise ConfigError(f"calibration: need ({robot.n},) finite offsets in rad, got shape {a.shape}")
    return a


# ------------------------------------------------------------------------------------------------------------
# Serial.


class SerialSink:
    """Joint commands to the servos as protocol frames over a :class:`~kinemimic.servo.SerialLink`.

    ``send`` encodes the pose (``protocol`` frames through the robot's :class:`ServoMap` and the calibration
    offsets; the native sequence number is the command's index in the run) and returns at once. The link's
    writer thread gets one frame at a time; frames that come while it is busy wait in a short backlog
    (``max_backlog`` frames, the oldest dropped beyond it: a slow link gets the newest poses, a late tick's
    catch-up burst loses nothing). While the device is away, commands are counted in ``skipped`` and not
    queued; when the link reopens it (with backoff), the backlog is discarded and the robot first gets the
    current pose (the newest command, ``resent``), then the stream goes on. Write times (bytes handed to the
    port) are recorded in ``write_log`` on the given ``clock`` (the runtime's), and the delay from each
    command's tick to its bytes in :meth:`tick_to_write_ms`.

    ``link``: an existing link (a :class:`~kinemimic.servo.FakeLink` in tests); its ``on_reconnect`` and
    ``on_written`` are taken over. Otherwise a ``SerialLink(device, baud)`` is opened; a device that is
    missing at the start is retried in the background (``connected`` says whether it is open).
    """

    def __init__(
        self,
        device: str,
        robot: RobotModel,
        protocol: str | ServoProtocol = "native",
        baud: int = DEFAULT_BAUD,
        calibration: Calibration | ArrayLike | None = None,
        clock: Clock | None = None,
        link: Link | None = None,
        max_backlog: int = DEFAULT_BACKLOG,
    ) -> None:
        if max_backlog < 0:
            raise ConfigError(f"serial sink: max_backlog must be >= 0, got {max_backlog}")
        self.device = device
        self.robot = robot
        self.clock: Clock = clock if clock is not None else MonotonicClock()
        self.servo_map = ServoMap.from_profile(robot.profile["joints"])
        if tuple(self.servo_map.joint_names) != robot.joint_names:
            raise ConfigError(f"robot {robot.name}: the servo map's joints differ from the profile's")
        self.protocol = make_protocol(protocol) if isinstance(protocol, str) else protocol
        self.calibration = calibration_array(calibration, robot)
        self.baud = baud
        self.max_backlog = int(max_backlog)
        self.write_log = WriteLog()
        self.skipped = 0
        self.backlog_dropped = 0
        self.resent = 0
        # One lock for the loop's sends and the link thread's callbacks; reentrant because a synchronous link
        # (FakeLink) calls on_written from inside send.
        self._cond = threading.Condition(threading.RLock())
        # (t_arrival, t_tick) of the frame the link holds (0 or 1), and the frames waiting their turn
        self._in_flight: deque[tuple[float | None, float | None]] = deque()
        self._backlog: deque[tuple[bytes, float | None, float | None]] = deque()
        self._tick_to_write: deque[float] = deque(maxlen=200_000)
        self._count = 0
        self._latest: tuple[int, JointCommand] | None = None
        self._closed = False
        if link is None:
            link = SerialLink(
                device,
                baud,
                reconnect=True,
                queue_size=1,
                on_reconnect=self._on_reconnect,
                on_written=self._on_written,
                clock=self.clock.now,
            )
        else:
            link.on_reconnect = self._on_reconnect
            if hasattr(link, "on_written"):
                link.on_written = self._on_written  # type: ignore[attr-defined]
        self.link = link

    @property
    def connected(self) -> bool:
        return self.link.connected

    @property
    def dropped(self) -> int:
        """Commands that never reached the wire: skipped while the device was away, dropped from a full
        backlog, or replaced in the link's queue."""
        return self.skipped + self.backlog_dropped + self.link.stats().frames_dropped

    def encode(self, q_rad: ArrayLike, seq: int) -> bytes:
        """The frame for pose ``q_rad`` (n,) rad with sequence number ``seq`` (mod 65536)."""
        return self.protocol.encode(q_rad, self.servo_map, self.calibration, seq=seq & 0xFFFF)

    def send(self, cmd: JointCommand, t_arrival: float | None) -> None:
        with self._cond:
            if self._closed:
                return
            idx = self._count
            self._count += 1
            self._latest = (idx, cmd)
            if not self.link.connected:
                self.skipped += 1  # the reconnect sends the newest pose; stale ones would only delay it
                return
            frame = self.encode(cmd.q, idx)
            if self._in_flight:
                if self.max_backlog == 0:
                    self.backlog_dropped += 1
                    return
                if len(self._backlog) >= self.max_backlog:
                    self._backlog.popleft()
                    self.backlog_dropped += 1
                self._backlog.append((frame, t_arrival, cmd.t))
            else:
                self._hand(frame, t_arrival, cmd.t)

    def _hand(self, frame: bytes, t_arrival: float | None, t_tick: float | None) -> None:
        """Give the link a frame (under the lock; the link holds at most one of ours)."""
        self._in_flight.append((t_arrival, t_tick))
        self.link.send(frame)

    def _on_written(self, t_write: float, nbytes: int) -> None:
        with self._cond:
            t_arrival, t_tick = self._in_flight.popleft() if self._in_flight else (None, None)
            if t_tick is not None:
                self._tick_to_write.append(t_write - t_tick)
            if self._backlog and not self._in_flight:
                try:
                    self._hand(*self._backlog.popleft())
                except KinemimicError as exc:  # the link was closed meanwhile
                    log.debug("serial %s: %s", self.device, exc)
            self._cond.notify_all()
        self.write_log.record(t_write, t_arrival)

    def _on_reconnect(self) -> None:
        """On the link's thread, after it reopened the device: the current pose first."""
        with self._cond:
            self.backlog_dropped += len(self._backlog)
            self._backlog.clear()  # whatever waited while the device went away is stale
            self._in_flight.clear()  # the frame the link kept is replaced by the current pose
            if self._latest is not None:
                idx, cmd = self._latest
                try:
                    self._hand(self.encode(cmd.q, idx), None, None)
                    self.resent += 1
                except KinemimicError as exc:
                    log.warning("serial %s: could not resend the pose after reconnecting: %s", self.device, exc)
            self._cond.notify_all()

    def close(self, drain_timeout_s: float = 0.5) -> None:
        """Write what is waiting (the final safe pose) if the device is there, then close the link."""
        with self._cond:
            if self._closed:
                return
            self._closed = True
            if self.link.connected:
                self._cond.wait_for(lambda: not self._backlog and not self._in_flight, drain_timeout_s)
        self.link.close()

    def report(self) -> dict[str, Any]:
        s = self.link.stats()
        return {
            "sink": "serial",
            "device": self.device,
            "protocol": self.protocol.name,
            "baud": self.baud,
            "commands": self._count,
            "frames_written": s.frames_written,
            "bytes_written": s.bytes_written,
            "frames_dropped": s.frames_dropped + self.backlog_dropped,
            "skipped_while_disconnected": self.skipped,
            "resent_on_reconnect": self.resent,
            "reconnects": s.reconnects,
            "write_errors": s.write_errors,
            "connected": s.connected,
            "last_error": s.last_error,
            "tick_to_write_ms": self.tick_to_write_ms(),
        }

    def tick_to_write_ms(self) -> dict[str, Any]:
        """The sink's own delay, from the tick that made a command to its bytes written (ms summary)."""
        with self._cond:
            values = list(self._tick_to_write)
        return summary_ms(values)

    def __repr__(self) -> str:
        return f"SerialSink({self.device!r}, protocol={self.protocol.name!r})"


# ------------------------------------------------------------------------------------------------------------
# Physics.


class SimSink:
    """The robot in MuJoCo physics, driven live by the commands.

    With ``threaded`` (the default) the simulation steps in its own thread at ``rate_hz`` on the real clock
    (absolute deadlines), each step commanding the newest pose received (servos hold their last target), so
    the loop only stores the pose. ``threaded=False`` steps once per command inside ``send`` (deterministic,
    for tests on a fake clock). ``seed`` draws the servos' backlash offsets; ``backlash=False`` removes them.
    :meth:`measured_up` and :meth:`imu_rp` are the simulated IMU's readings, for :class:`ImuFeedback`
    (``imu`` records that the spec asked for it). :meth:`report` says whether the robot fell, when, and its
    largest tilt.

    The simulation has its own copy of the robot model: the pipeline's model is not thread-safe.
    """

    def __init__(
        self,
        robot: RobotModel,
        *,
        rate_hz: float = 50.0,
        seed: int = 0,
        backlash: bool = True,
        imu: bool = False,
        threaded: bool = True,
    ) -> None:
        if not (rate_hz > 0 and math.isfinite(rate_hz)):
            raise ConfigError(f"sim sink: rate_hz={rate_hz} must be a positive number of Hz")
        self.robot = robot
        self.rate_hz = float(rate_hz)
        self.imu = bool(imu)
        self.threaded = bool(threaded)
        own_model = RobotModel(robot.profile_path, robot.profile)
        self.physics = LivePhysics(own_model, seed=seed, backlash=backlash, dt_s=1.0 / self.rate_hz)
        self.commands = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        if self.threaded:
            self._thread = threading.Thread(target=self._main, name="kinemimic-sim", daemon=True)
            self._thread.start()

    def send(self, cmd: JointCommand, t_arrival: float | None) -> None:
        self.commands += 1
        self.physics.set_target(cmd.q)
        if not self.threaded:
            self.physics.step()

    def _main(self) -> None:
        clock = MonotonicClock(spin_s=0.0)
        period = 1.0 / self.rate_hz
        t0 = clock.now()
        k = 0
        while not self._stop.is_set():
            deadline = t0 + k * period
            remaining = deadline - clock.now()
            if remaining > 0 and self._stop.wait(remaining):
                return
            self.physics.step()
            k = max(k + 1, math.floor((clock.now() - t0) / period))  # late: skip, do not catch up

    def imu_rp(self) -> tuple[float, float]:
        """The simulated IMU's torso inclination (roll, pitch) rad, as of the latest step."""
        return self.physics.imu_rp()

    def measured_up(self) -> FloatArray | None:
        """The world's up (3,) in the torso frame as the simulated IMU measures it (None before a step)."""
        return self.physics.up_torso()

    def measured_gyro(self) -> FloatArray | None:
        """The torso's angular velocity (3,) rad/s as the simulated gyroscope measures it (None before a step)."""
        return self.physics.gyro()

    @property
    def fell(self) -> bool:
        return self.physics.fell

    def close(self, timeout_s: float = 2.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)

    def report(self) -> dict[str, Any]:
        return {"sink": "sim", "commands": self.commands, "imu_feedback": self.imu, **self.physics.summary()}

    def __repr__(self) -> str:
        return f"SimSink({self.robot.name!r})"


class ImuFeedback:
    """A pipeline whose ``step`` gets the IMU correction of paper §5.4, the ground's inclination under the
    support foot (:class:`kinemimic.imu.GroundTilt`), from the robot's measured up direction
    ``measured_up()`` (3,) in the torso frame (e.g. :meth:`SimSink.measured_up`; None: no reading yet), its
    gyroscope ``measured_gyro()`` (3,) rad/s (optional) and the joint angles last commanded.

    Everything else (``hold``, ``mode``, ``robot``, ``calibration``) is the wrapped pipeline's, so the runtime
    takes it in the pipeline's place; ``reset`` also clears the estimate.
    """

    def __init__(
        self,
        pipeline: Any,
        measured_up: Callable[[], ArrayLike | None],
        measured_gyro: Callable[[], ArrayLike | None] | None = None,
        settings: ImuSettings | None = None,
    ) -> None:
        object.__setattr__(self, "pipeline", pipeline)
        object.__setattr__(self, "measured_up", measured_up)
        object.__setattr__(self, "measured_gyro", measured_gyro)
        object.__setattr__(self, "ground", GroundTilt(pipeline.robot, settings))
        object.__setattr__(self, "_q_last", None)

    @property
    def correction_rp(self) -> FloatArray:
        """The inclination (roll, pitch) rad passed to the balance."""
        return self.ground.rp.copy()

    def step(self, skeleton: Any) -> JointCommand:
        up = self.measured_up()
        q = self._q_last
        rp = self.ground.rp
        if up is not None and q is not None:
            gyro = self.measured_gyro() if self.measured_gyro is not None else None
            rp = self.ground.update(up, q, gyro)
        cmd = self.pipeline.step(skeleton, imu_rp=(float(rp[0]), float(rp[1])))
        object.__setattr__(self, "_q_last", cmd.q)
        return cmd

    def hold(self, t: float) -> JointCommand:
        cmd = self.pipeline.hold(t)
        object.__setattr__(self, "_q_last", cmd.q)
        return cmd

    def reset(self) -> None:
        self.ground.reset()
        object.__setattr__(self, "_q_last", None)
        self.pipeline.reset()

    def __getattr__(self, name: str) -> Any:
        return getattr(self.pipeline, name)

    def __setattr__(self, name: str, value: Any) -> None:
        setattr(self.pipeline, name, value)  # ``mode`` switches reach the pipeline


# ------------------------------------------------------------------------------------------------------------
# Recording.


class MotionRecorder:
    """Keeps the commands it gets as a :class:`~kinemimic.motion.Motion` (``t`` from the first kept command,
    ``fps`` = ``rate_hz``). :attr:`recording` gates what is kept (:meth:`start` / :meth:`stop`); ``mode`` and
    ``source`` label the motion; the clock time of its first frame goes in ``meta["clock_t0_s"]``.
    Thread-safe: the loop sends, another thread may start, stop or read."""

    def __init__(
        self,
        robot: RobotModel,
        rate_hz: float = 50.0,
        *,
        mode: str = "show",
        source: str = "",
        recording: bool = True,
    ) -> None:
        self.robot = robot
        self.rate_hz = float(rate_hz)
        self.mode = mode
        self.source = source
        self.recording = recording
        self._lock = threading.Lock()
        self._t: list[float] = []
        self._q: list[FloatArray] = []
        self._stability: list[int] = []
        self._com: list[FloatArray] = []

    def start(self) -> None:
        self.recording = True

    def stop(self) -> None:
        self.recording = False

    def send(self, cmd: JointCommand, t_arrival: float | None) -> None:
        if not self.recording:
            return
        with self._lock:
            if self._t and cmd.t <= self._t[-1]:
                return  # a motion's time must increase
            self._t.append(float(cmd.t))
            self._q.append(cmd.q)
            self._stability.append(int(cmd.stability))
            self._com.append(cmd.com)

    def __len__(self) -> int:
        with self._lock:
            return len(self._t)

    def motion(self) -> Motion | None:
        """What was kept so far, or None when nothing was."""
        with self._lock:
            if not self._t:
                return None
            t = np.array(self._t)
            q = np.array(self._q)
            st = np.array(self._stability, dtype=np.int8)
            com = np.array(self._com)
        meta = {"kind": "live", "clock_t0_s": float(t[0]), "rate_hz": self.rate_hz}
        return Motion(
            t=t - t[0],
            q=q,
            joint_names=self.robot.joint_names,
            fps=self.rate_hz,
            robot=self.robot.name,
            mode=self.mode,
            stability=st,
            com=com,
            source=self.source,
            meta=meta,
        )

    def close(self) -> None:
        pass


class FileSink(MotionRecorder):
    """Records every command as a motion and writes it to ``path`` (``.npz``) atomically on :meth:`close`
    (nothing is written when no command came). A failed write is kept in ``error`` (and logged)."""

    def __init__(
        self,
        path: str | Path,
        robot: RobotModel,
        rate_hz: float = 50.0,
        *,
        mode: str = "show",
        source: str = "",
    ) -> None:
        super().__init__(robot, rate_hz, mode=mode, source=source)
        self.path = Path(path)
        self.written: Path | None = None
        self.error: BaseException | None = None
        self._closed = False

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self.recording = False
        motion = self.motion()
        if motion is None:
            log.warning("file sink %s: no commands, nothing written", self.path)
            return
        try:
            self.written = motion.save(self.path)
        except OSError as exc:
            self.error = exc
            log.error("file sink %s: cannot write: %s", self.path, exc)

    def report(self) -> dict[str, Any]:
        return {
            "sink": "file",
            "path": str(self.path),
            "frames": len(self),
            "written": self.written is not None,
            "error": None if self.error is None else str(self.error),
        }

    def __repr__(self) -> str:
        return f"FileSink({str(self.path)!r})"


# ------------------------------------------------------------------------------------------------------------
# Specs.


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
