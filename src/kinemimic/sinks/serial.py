"""The robot's servos over a serial link: :class:`SerialSink` encodes each command with a wire protocol
(:mod:`kinemimic.servo`) and hands the frame to the link's writer thread.

Calibration (per-robot servo horn offsets, :class:`~kinemimic.calibration.Calibration`) is a fact of one
physical robot, so only this sink applies it (``a = sign * (q + c) + offset``, docs/protocol.md): the physics
robot and motion files get the model's angles.
"""

from __future__ import annotations

import logging
import threading
from collections import deque
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kinemimic.calibration import Calibration
from kinemimic.errors import ConfigError, KinemimicError
from kinemimic.motion import JointCommand
from kinemimic.robot.model import RobotModel
from kinemimic.servo import Link, SerialLink, ServoMap, ServoProtocol, make_protocol
from kinemimic.timing import Clock, MonotonicClock, WriteLog, summary_ms

__all__ = ["DEFAULT_BACKLOG", "DEFAULT_BAUD", "SerialSink", "calibration_array"]

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]

DEFAULT_BAUD = 115200
#: Frames that may wait for a busy link (80 ms at 50 Hz): enough for a late tick's catch-up burst; on a link
#: slower than the command rate it is also the extra lag, so a slow link may want ``backlog=1``.
DEFAULT_BACKLOG = 4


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
