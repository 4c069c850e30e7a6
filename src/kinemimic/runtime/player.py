"""Playing a recorded motion live: :class:`MotionPlayer` sends a motion to the sinks at the loop's rate, from the
robot's standing pose and back to it.

The loop runs on absolute deadlines on a :class:`~kinemimic.timing.Clock` (tick ``k`` at ``start + k /
rate_hz``; a tick that could only start more than a period late is skipped, not caught up): a cosine ramp
from the standing pose into the motion's first pose, the motion sampled at each tick (``speed`` times faster,
optionally looping), then a ramp back to the standing pose — at the end, on :meth:`~MotionPlayer.stop`, an
``off``/``stop`` command, ``duration_s`` or Ctrl-C. Every pose is clamped to the joint limits and each step to
the joint velocity limits before it reaches the sinks; a sink that fails is counted (``sink_errors``) and the
others go on. Poses are rad in the profile's order.
"""

from __future__ import annotations

import logging
import math
import queue
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from kinemimic.errors import ConfigError, KinemimicError
from kinemimic.motion import JointCommand, Motion
from kinemimic.runtime.watchdog import Ramp, limit_step
from kinemimic.sinks.base import send_all
from kinemimic.timing import run_on_deadlines

__all__ = ["MotionPlayer", "PlayResult"]

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]

IN, PLAY, OUT = "in", "play", "out"


@dataclass(frozen=True)
class PlayResult:
    """How a playback ended: ``reason`` ``"end"`` (the motion's end), ``"duration"``, ``"stop"``
    (:meth:`MotionPlayer.stop` or a command) or ``"interrupted"`` (Ctrl-C); ``ticks`` executed, ``missed``
    deadlines, ``frames`` sent from the motion (not the ramps), ``loops`` completed, ``duration_s`` from the
    first tick to the last."""

    reason: str
    ticks: int
    missed: int
    frames: int
    loops: int
    duration_s: float
    sink_errors: int = 0


class MotionPlayer:
    """Plays ``motion`` for ``robot`` to ``sinks`` (see the module docstring).

    ``clock``: the runtime's clock (default :class:`~kinemimic.runtime.MonotonicClock`). ``ramp_s``: the
    least duration (s) of the ramps into and out of the motion (longer when a joint's velocity limit needs
    it). ``commands``: a queue of command ids (the keyboard's); ``off`` and ``stop`` end the playback.
    Sinks are closed at the end. The played frames carry ``held=False``, the ramps ``held=True``.
    """

    def __init__(
        self,
        motion: Motion,
        robot: Any,
        sinks: list[Any],
        *,
        clock: Any = None,
        rate_hz: float = 50.0,
        speed: float = 1.0,
        loop: bool = False,
        ramp_s: float = 1.5,
        commands: queue.Queue[str] | None = None,
    ) -> None:
        from kinemimic.runtime import LoopStats, MonotonicClock

        if motion.joint_names != tuple(robot.joint_names):
            raise ConfigError(f"the motion holds joints of {motion.robot!r}, not of {robot.name!r}")
        if len(motion) == 0:
            raise ConfigError("the motion has no frames")
        if not (speed > 0 and math.isfinite(speed)):
            raise ConfigError(f"--speed {speed}: must be a positive number")
        if not (rate_hz > 0 and math.isfinite(rate_hz)):
            raise ConfigError(f"rate {rate_hz} Hz: must be positive")
        if not ramp_s >= 0:
            raise ConfigError(f"--ramp {ramp_s}: must be >= 0 s")
        self.motion = motion
        self.robot = robot
        self.sinks = list(sinks)
        self.clock = clock if clock is not None else MonotonicClock()
        self.period_s = 1.0 / rate_hz
        self.speed = float(speed)
        self.loop = bool(loop)
        self.ramp_s = float(ramp_s)
        self.commands: queue.Queue[str] = commands if commands is not None else queue.Queue()
        self.stats = LoopStats()
        self._standing = np.array(robot.standing_q, dtype=np.float64)
        self._v_max = np.asarray(robot.max_velocity_rad_s, dtype=np.float64)
        self._lo = np.asarray(robot.lower_rad, dtype=np.float64)
        self._hi = np.asarray(robot.upper_rad, dtype=np.float64)
        #: One loop: the motion then one frame interval back to its start (as ``Motion.loop`` joins them).
        self._period = motion.duration_s + (1.0 / motion.fps if motion.fps > 0 else self.period_s)
        self._stop_requested = False
        self._ran = False
        #: sink failures (each send that raised), as the runtime counts them
        self.sink_errors = 0

    def stop(self) -> None:
        """End the playback (thread-safe): ramp to the standing pose, then :meth:`run` returns."""
        self._stop_requested = True

    def run(self, duration_s: float | None = None) -> PlayResult:

        if self._ran:
            raise KinemimicError("MotionPlayer.run: a player runs once (its sinks are closed at the end)")
        if duration_s is not None and not duration_s >= 0:
            raise ConfigError(f"--duration {duration_s}: must be >= 0 s")
        self._ran = True
        self._duration = duration_s
        self._t0 = self.clock.now()
        self._phase = IN
        q_first = self._clip(self.motion.q[0])
        self._ramp = Ramp.plan(self._standing, q_first, self._t0, self._v_max, self.ramp_s)
        self._play_t0 = 0.0
        self._q_out = self._standing.copy()
        self._t_out: float | None = None
        self._reason: str | None = None
        self._finished = False
        self._frames = 0
        self._loops = 0
        self._t_last = self._t0
        try:
            try:
                self._run_loop()
            except KeyboardInterrupt:
                self._begin_out(self.clock.now(), "interrupted")
                self._run_loop()
        finally:
            for sink in self.sinks:
                try:
                    sink.close()
                except Exception:  # closing one sink must not keep the others open
                    pass
        return PlayResult(
            self._reason or "end",
            self.stats.ticks,
            self.stats.missed,
            self._frames,
            self._loops,
            self._t_last - self._t0,
            self.sink_errors,
        )

    def _clip(self, q: FloatArray) -> FloatArray:
        return np.clip(q, self._lo, self._hi)

    def _run_loop(self) -> None:

        def tick(now: float) -> None:
            self._tick(now)
            self._t_last = now

        run_on_deadlines(self.clock, self.period_s, self._t0, lambda: self._finished, tick, self.stats)

    def _begin_out(self, now: float, reason: str) -> None:

        if self._phase == OUT:
            return
        self._phase = OUT
        self._reason = reason
        self._ramp = Ramp.plan(self._q_out, self._standing, now, self._v_max, self.ramp_s)

    def _tick(self, now: float) -> None:

        while True:
            try:
                c = self.commands.get_nowait()
            except queue.Empty:
                break
            if c in ("off", "stop"):
                self._stop_requested = True
        if self._stop_requested:
            self._begin_out(now, "stop")
        elif self._duration is not None and now - self._t0 >= self._duration:
            self._begin_out(now, "duration")
        cmd: JointCommand | None = None
        if self._phase == IN:
            if self._ramp.done(now):
                self._phase = PLAY
                self._play_t0 = now
            else:
                cmd = JointCommand(t=now, q=self._ramp.at(now), held=True)
        if self._phase == PLAY:
            cmd = self._play(now)
        if self._phase == OUT:
            cmd = JointCommand(t=now, q=self._ramp.at(now), held=True)
            if self._ramp.done(now):
                self._finished = True
        if cmd is None:  # not reached: every phase makes a command
            return
        q = self._clip(np.asarray(cmd.q))
        if self._t_out is not None:
            q = limit_step(self._q_out, q, self._v_max, now - self._t_out)
        cmd = JointCommand(t=now, q=q, stability=cmd.stability, com=cmd.com, held=cmd.held)
        for sink, exc in send_all(self.sinks, cmd, None):  # as the runtime does: counted, the others go on
            self.sink_errors += 1
            if self.sink_errors == 1:
                log.warning("sink %r: %s", sink, exc)
        self._q_out = q
        self._t_out = now

    def _play(self, now: float) -> JointCommand | None:
        m = self.motion
        tau = (now - self._play_t0) * self.speed
        if self.loop:
            self._loops = int(tau // self._period)
            tau -= self._loops * self._period
            tau = min(tau, m.duration_s)  # the interval joining the end to the start: hold the last pose
        elif tau > m.duration_s + 1e-9:
            self._begin_out(now, "end")
            return None
        t = m.t[0] + tau
        i = min(int(np.searchsorted(m.t, t + 1e-9, side="right")) - 1, len(m) - 1)
        i = max(i, 0)
        self._frames += 1
        return JointCommand(t=now, q=m.sample(t), stability=int(m.stability[i]), com=m.com[i], held=False)
