"""Commands kept as a motion: :class:`MotionRecorder` (in memory, started and stopped) and :class:`FileSink`
(``file:OUT.npz``, written atomically on close)."""

from __future__ import annotations

import logging
import threading
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from kinemimic.motion import JointCommand, Motion
from kinemimic.robot.model import RobotModel

__all__ = ["FileSink", "MotionRecorder"]

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]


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
