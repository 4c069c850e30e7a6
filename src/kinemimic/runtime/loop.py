"""The real-time loop: skeletons in, joint commands out at 50 Hz on absolute deadlines.

:class:`Runtime` ties a live source, the operator selection, the pipeline, the command state machine, the
watchdog and the sinks together. Tick ``k`` is due at ``start + k * period`` (never "sleep one period after
the work", so the rate does not drift); a tick that could only start more than one period late is counted as
missed and skipped, with the loop waiting for the next deadline (no catching up). Each tick:

1. drains the command queue (``stop``, ``start``, ``off``, ``switch_operator``, ``show_mode``,
   ``mirror_mode``);
2. drains the source's frames (15-30 Hz) through the operator selection; the operator's skeletons feed the
   watchdog;
3. decides the command: imitation (``pipeline.step`` on the latest skeleton, or on the last two blended by
   time with ``skeleton="interpolate"``; ``pipeline.hold`` between frames with ``skeleton="hold"``, which uses
   each 25 Hz frame twice as the paper does), a hold (stopped, or no skeleton for 0.5 s), a cosine ramp to the
   robot's safe standing pose (nobody is the operator; no skeleton for 2 s; ``off``; Ctrl-C; the end of a
   run), or a smooth blend back into imitation (after any of these, an operator change or a mode change);
4. hands the command to every sink. Sinks never block the loop: the one that writes to hardware does so in its
   own thread (:class:`~kinemimic.sinks.ThreadedSink`) and records when the bytes were written, for the latency
   statistics.

Every run ends with the robot in its safe standing pose: the last commands the sinks get ramp there. Poses are
``q`` (n,) rad in the robot profile's order; times s on the runtime's clock.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
import queue
import sys
import threading
from collections import Counter, deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from kinemimic.errors import ConfigError, KinemimicError
from kinemimic.motion import JointCommand
from kinemimic.runtime.commands import ControlState, apply_command, put_command
from kinemimic.runtime.latency import camera_latency
from kinemimic.runtime.stats import LoopStats
from kinemimic.runtime.watchdog import Blend, Ramp, Watchdog, WatchdogState, limit_step
from kinemimic.sinks.base import Sink, send_all
from kinemimic.skeleton import Skeleton
from kinemimic.sources.operator import OperatorSelector, OperatorSettings, operator_time
from kinemimic.timing import Clock, MonotonicClock, WriteLog, run_on_deadlines, summary_ms

if TYPE_CHECKING:
    from kinemimic.sources.base import LiveSource

__all__ = ["RunResult", "Runtime", "RuntimeSettings"]

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
SKELETON_MODES = ("hold", "interpolate")
#: fresh frames between checks of their rate, and how far it may differ from the pipeline's before the moving
#: averages are re-sized to it (:meth:`Runtime._follow_step_rate`)
STEP_RATE_FRAMES = 25
STEP_RATE_TOLERANCE = 0.2


# ------------------------------------------------------------------------------------------------------------
# The runtime.


@dataclass(frozen=True)
class RuntimeSettings:
    """Settings of the loop (times in s, rates in Hz).

    ``skeleton``: ``"hold"`` (use the latest frame until the next; the pipeline's ``hold`` between frames) or
    ``"interpolate"`` (blend the last two frames by time, one frame interval behind, gaps over
    ``max_interpolation_gap_s`` are not blended). ``hold_after_s`` / ``safe_after_s``: the watchdog's hold and
    safe-pose thresholds. ``safe_ramp_s``: the least duration of a ramp to the standing pose (longer when a
    joint would exceed its velocity limit); ``resume_ramp_s``: the least duration of a blend back into
    imitation. ``start_stopped``: begin in the stopped state (wait for ``start``). ``velocity_guard``: clip
    every command to the robot's joint velocity limits relative to the previous one (the last safety net
    before the sinks; each clipped tick is counted in ``stats()["velocity_clamped"]``). ``switch_interval_s``:
    the interpreter's thread switch interval during a run (``sys.setswitchinterval``; None leaves it),
    shortened so that a busy source thread cannot delay a tick by the default 5 ms. ``realtime_priority``:
    opt-in ``SCHED_FIFO`` priority (1-99) for the loop's thread during a run, on Linux, when permitted (root
    or ``CAP_SYS_NICE``); when refused, the run goes on at normal priority (``stats()["realtime"]`` says
    which).
    """

    rate_hz: float = 50.0
    skeleton: str = "hold"
    hold_after_s: float = 0.5
    safe_after_s: float = 2.0
    safe_ramp_s: float = 1.5
    resume_ramp_s: float = 0.5
    max_interpolation_gap_s: float = 0.2
    operator: OperatorSettings = field(default_factory=OperatorSettings)
    start_stopped: bool = False
    velocity_guard: bool = True
    switch_interval_s: float | None = 0.0005
    realtime_priority: int | None = None

    def __post_init__(self) -> None:
        if not (self.rate_hz > 0 and math.isfinite(self.rate_hz)):
            raise ConfigError(f"rate_hz={self.rate_hz}: must be a positive number of Hz")
        if self.skeleton not in SKELETON_MODES:
            raise ConfigError(f"skeleton={self.skeleton!r}: must be one of {', '.join(SKELETON_MODES)}")
        if not 0 < self.hold_after_s <= self.safe_after_s:
            raise ConfigError(
                f"hold_after_s={self.hold_after_s}, safe_after_s={self.safe_after_s}: need "
                "0 < hold_after_s <= safe_after_s"
            )
        for name in ("safe_ramp_s", "resume_ramp_s", "max_interpolation_gap_s"):
            if not getattr(self, name) >= 0:
                raise ConfigError(f"{name}={getattr(self, name)}: must be >= 0 s")
        if self.switch_interval_s is not None and not self.switch_interval_s > 0:
            raise ConfigError(f"switch_interval_s={self.switch_interval_s}: must be > 0 s or None")
        if self.realtime_priority is not None and not 1 <= self.realtime_priority <= 99:
            raise ConfigError(f"realtime_priority={self.realtime_priority}: must be 1-99 or None")


@dataclass(frozen=True)
class RunResult:
    """How a run ended: ``reason`` is ``"off"`` (the command), ``"duration"``, ``"stop"``
    (:meth:`Runtime.stop`), ``"source_ended"``, ``"interrupted"`` (Ctrl-C) or ``"error"``; ``ticks`` executed;
    ``duration_s`` from the first tick to the last (including the final ramp)."""

    reason: str
    ticks: int
    duration_s: float


class Runtime:
    """The 50 Hz imitation loop.

    ``pipeline``: anything with ``step(skeleton) -> JointCommand``, ``hold(t) -> JointCommand``, ``reset()``,
    a settable ``mode`` and a ``robot`` with ``standing_q`` (n,) rad and ``max_velocity_rad_s`` (n,) rad/s
    (:class:`kinemimic.pipeline.Pipeline`). ``source``: a :class:`~kinemimic.sources.live.LiveSource` (started
    by :meth:`run`). ``sinks``: :class:`Sink` objects. ``clock``: a :class:`~kinemimic.timing.Clock`
    (default :class:`MonotonicClock`); the source and sinks must stamp times on the same time base.
    ``commands``: the command queue to read (a new one by default, :attr:`commands`).

    :meth:`run` blocks until the run ends (always in the safe standing pose) and closes the source and sinks,
    so a Runtime runs once. :meth:`stop` and :meth:`command` may be called from other threads (before the run
    too: a stop requested before :meth:`run` ends the run at its first tick).
    """

    def __init__(
        self,
        pipeline: Any,
        source: LiveSource,
        sinks: Sequence[Sink] = (),
        clock: Clock | None = None,
        settings: RuntimeSettings | None = None,
        commands: queue.Queue[str] | None = None,
    ) -> None:
        self.pipeline = pipeline
        self.source = source
        self.sinks = list(sinks)
        self.clock: Clock = clock if clock is not None else MonotonicClock()
        self.settings = settings or RuntimeSettings()
        self.commands: queue.Queue[str] = commands if commands is not None else queue.Queue(maxsize=64)
        robot = pipeline.robot
        self._standing = self._safe_pose(pipeline)
        n = self._standing.shape[0]
        self._v_max = np.broadcast_to(np.asarray(robot.max_velocity_rad_s, dtype=np.float64), (n,)).copy()
        self.period_s = 1.0 / self.settings.rate_hz
        self.operator = OperatorSelector(self.settings.operator)
        self.watchdog = Watchdog(self.settings.hold_after_s, self.settings.safe_after_s)
        self.loop_stats = LoopStats()
        self._stop_event = threading.Event()
        self._running = False
        self.result: RunResult | None = None
        #: Whether the last run got its SCHED_FIFO priority (``settings.realtime_priority``).
        self.realtime = False
        self._init_state()

    @staticmethod
    def _safe_pose(pipeline: Any) -> FloatArray:
        """The pose (n,) rad the runtime parks the robot in: ``pipeline.safe_q`` when the pipeline has one,
        else the robot's ``standing_q`` plus the pipeline's per-joint ``calibration`` offsets (if any), so
        that the safe pose is commanded on the same scale as the pipeline's own commands."""
        safe = getattr(pipeline, "safe_q", None)
        if safe is not None:
            return np.array(safe, dtype=np.float64)
        q = np.array(pipeline.robot.standing_q, dtype=np.float64)
        cal = getattr(pipeline, "calibration", None)
        if cal is not None:
            q = q + np.broadcast_to(np.asarray(cal, dtype=np.float64), q.shape)
        return q

    @property
    def safe_q(self) -> FloatArray:
        """The safe standing pose (n,) rad every run ends in."""
        return self._standing.copy()

    def _init_state(self) -> None:
        self.control = ControlState.STOPPED if self.settings.start_stopped else ControlState.RUNNING
        self.last_command: JointCommand | None = None
        self._q_out = self._standing.copy()
        self._t_out: float | None = None
        self._from_pipeline = False
        self._blend: Blend | None = None
        self._blend_pending = True
        self._reset_pending = True
        self._safe_ramp: Ramp | None = None
        self._end_ramp: Ramp | None = None
        self._end_reason: str | None = None
        self._finished = False
        self._hist: deque[tuple[Skeleton, float]] = deque(maxlen=2)
        self._op_id: int | None = None
        self._last_fed_t: float | None = None
        self._last_frame_arrival: float | None = None
        self._t_step: float | None = None
        self._origin: float | None = None
        self._step_intervals: deque[float] = deque(maxlen=1000)
        self._fed_dt: deque[float] = deque(maxlen=STEP_RATE_FRAMES)
        self._fed_count = 0
        self._duration_s: float | None = None
        self._t0 = 0.0
        self._t_last_tick = 0.0
        self.counters: Counter[str] = Counter()
        self.command_log: deque[tuple[float, str]] = deque(maxlen=256)

    # ----------------------------------------------------------------------------------------------- control

    def command(self, command: str) -> bool:
        """Queue a command id (thread-safe); False when the queue is full."""
        return put_command(self.commands, command)

    def stop(self) -> None:
        """End the run (thread-safe): the loop ramps to the safe standing pose, then :meth:`run` returns."""
        self._stop_event.set()

    @property
    def operator_id(self) -> int | None:
        return self.operator.operator_id

    def status(self) -> dict[str, Any]:
        """A snapshot for displays: control state, operator, watchdog state, pipeline mode."""
        now = self.clock.now()
        return {
            "control": str(self.control),
            "operator": self.operator.operator_id,
            "watchdog": str(self.watchdog.state(now)),
            "mode": getattr(self.pipeline, "mode", None),
            "ending": self._end_reason,
        }

    # ---------------------------------------------------------------------------------------------------- run

    def run(self, duration_s: float | None = None) -> RunResult:
        """Run until ``duration_s`` s have passed (None: until ``off``, :meth:`stop`, the source's end or
        Ctrl-C), then ramp to the safe standing pose; close the source and the sinks. A second Ctrl-C during
        the final ramp aborts it (KeyboardInterrupt propagates after the sinks are closed)."""
        if self._running or self.result is not None:
            raise KinemimicError("Runtime.run: a Runtime runs once (its source and sinks are closed at the end)")
        if duration_s is not None and not duration_s >= 0:
            raise ConfigError(f"duration={duration_s}: must be >= 0 s")
        self._running = True
        self._init_state()
        self._duration_s = duration_s
        old_switch = sys.getswitchinterval()
        if self.settings.switch_interval_s is not None:
            sys.setswitchinterval(self.settings.switch_interval_s)
        restore_priority = None
        try:
            self.source.start()  # before raising the priority: the source's thread must not inherit it
            restore_priority = self._enter_realtime()
            self._t0 = self.clock.now()
            self._t_last_tick = self._t0
            self.watchdog.reset(self._t0)
            self.operator.reset()
            try:
                self._loop()
            except KeyboardInterrupt:
                self._begin_end(self.clock.now(), "interrupted")
                self._loop()
            except Exception:
                if self._end_ramp is None or self._end_reason != "error":
                    self._begin_end(self.clock.now(), "error")
                    try:
                        self._loop()
                    except Exception:  # the ramp failed too (a broken sink): nothing more can be done
                        log.exception("could not ramp to the safe pose after an error")
                raise
        finally:
            if restore_priority is not None:
                restore_priority()
            self._close()
            sys.setswitchinterval(old_switch)
            self._running = False
        self.result = RunResult(self._end_reason or "stop", self.loop_stats.ticks, self._t_last_tick - self._t0)
        return self.result

    def _enter_realtime(self) -> Callable[[], None] | None:
        """Switch the calling thread to SCHED_FIFO (``settings.realtime_priority``); the undo, or None."""
        prio = self.settings.realtime_priority
        self.realtime = False
        if prio is None:
            return None
        if not hasattr(os, "sched_setscheduler"):
            log.warning("realtime_priority: not supported on this platform; running at normal priority")
            return None
        try:
            policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
        except OSError as exc:
            log.warning("realtime_priority=%d refused (%s); running at normal priority", prio, exc)
            return None
        self.realtime = True

        def restore() -> None:
            try:
                os.sched_setscheduler(0, policy, param)
            except OSError:
                log.warning("could not restore the loop thread's scheduling policy")

        return restore

    def _close(self) -> None:
        for sink in self.sinks:
            try:
                sink.close()
            except Exception:  # closing one sink must not keep the others open
                log.exception("closing sink %r failed", sink)
        try:
            self.source.close()
        except Exception:
            log.exception("closing source %r failed", self.source)

    def _loop(self) -> None:
        def tick(now: float) -> None:
            self._tick(now)
            self._t_last_tick = now

        run_on_deadlines(self.clock, self.period_s, self._t0, lambda: self._finished, tick, self.loop_stats)

    # --------------------------------------------------------------------------------------------------- tick

    def _tick(self, now: float) -> None:
        self._drain_commands(now)
        if self._end_ramp is None:
            if self._stop_event.is_set():
                self._begin_end(now, "stop")
            elif self._duration_s is not None and now - self._t0 >= self._duration_s:
                self._begin_end(now, "duration")
        fresh = self._poll_source()
        if self._end_ramp is None and self.source.done and not fresh:
            last = self._last_frame_arrival
            if last is None or now - last >= self.settings.hold_after_s:
                self._begin_end(now, "source_ended")
        cmd, t_arrival = self._decide(now, fresh)
        self._send(cmd, t_arrival)

    def _drain_commands(self, now: float) -> None:
        while True:
            try:
                command = self.commands.get_nowait()
            except queue.Empty:
                return
            self._handle_command(command, now)

    def _handle_command(self, command: str, now: float) -> None:
        effect = apply_command(self.control, command)
        if not effect.known:
            self.counters["unknown_commands"] += 1
            log.warning("unknown command %r ignored", command)
            return
        self.counters["commands"] += 1
        self.command_log.append((now, command))
        if effect.switch_operator:
            self.operator.switch(now)
            self._forget_operator()
        if effect.mode is not None and getattr(self.pipeline, "mode", None) != effect.mode:
            self.pipeline.mode = effect.mode
            self._blend_pending = True
        if effect.resume:
            self._blend_pending = True
            self._reset_pending = True
        if effect.state is ControlState.OFF and self._end_ramp is None:
            self._begin_end(now, "off")
        self.control = effect.state

    def _forget_operator(self) -> None:
        self._op_id = None
        self._hist.clear()
        self._last_fed_t = None

    def _poll_source(self) -> bool:
        fresh = False
        while (frame := self.source.get()) is not None:
            self.counters["frames"] += 1
            self._last_frame_arrival = frame.t_arrival
            op = self.operator.update(frame.bodies, frame.t_arrival)
            if op is None:
                continue
            if op.body_id != self._op_id:
                self._forget_operator()
                self._op_id = op.body_id
                self._reset_pending = True
                self._blend_pending = True
            self._hist.append((op, frame.t_arrival))
            # the latency's origin: the frame's capture time when the source knows it, else its arrival
            t_capture = getattr(frame, "t_capture", None)
            self._origin = frame.t_arrival if t_capture is None else t_capture
            self.watchdog.feed(frame.t_arrival)
            self.counters["operator_frames"] += 1
            fresh = True
        if self.operator.operator_id is None and self._op_id is not None:
            self._forget_operator()
        return fresh

    def _skeleton_for(self, now: float) -> tuple[Skeleton, float]:
        last, arrival = self._hist[-1]
        if self.settings.skeleton != "interpolate" or len(self._hist) < 2:
            return last, arrival
        prev, _ = self._hist[0]
        dt = last.t - prev.t
        if not 0.0 < dt <= self.settings.max_interpolation_gap_s:
            return last, arrival
        w = min(max((now - arrival) / dt, 0.0), 1.0)
        if w >= 1.0:
            return last, arrival
        p = prev.positions + w * (last.positions - prev.positions)
        state = np.minimum(prev.state, last.state)
        return Skeleton(prev.t + w * dt, p, state, last.body_id), arrival

    def _decide(self, now: float, fresh: bool) -> tuple[JointCommand, float | None]:
        if self._end_ramp is not None:
            q = self._end_ramp.at(now)
            if self._end_ramp.done(now):
                self._finished = True
            return self._own(now, q), None
        if self.control is ControlState.STOPPED:
            self._blend_pending = True
            return self._hold(now), None
        wd = self.watchdog.state(now)
        if wd is WatchdogState.OK and self._hist:
            return self._imitate(now, fresh)
        if wd is WatchdogState.SAFE or self.operator.operator_id is None:  # nobody leads: the safe pose
            self._blend_pending = True
            self._reset_pending = True
            if self._safe_ramp is None:
                self._safe_ramp = Ramp.plan(self._q_out, self._standing, now, self._v_max, self.settings.safe_ramp_s)
            return self._own(now, self._safe_ramp.at(now)), None
        if wd is WatchdogState.HOLD:
            self._blend_pending = True
        return self._hold(now), None

    def _imitate(self, now: float, fresh: bool) -> tuple[JointCommand, float | None]:
        self._safe_ramp = None
        if self._reset_pending:
            self.pipeline.reset()
            self._reset_pending = False
            self._last_fed_t = None
        skeleton, arrival = self._skeleton_for(now)
        if self.settings.skeleton == "hold":
            step = fresh or self._last_fed_t is None
        else:
            step = self._last_fed_t is None or skeleton.t > self._last_fed_t + 1e-9
            if not step and fresh and self._hist[-1][0].t < self._last_fed_t - 1e-9:
                self._hist = deque([self._hist[-1]], maxlen=2)  # the sender's clock restarted
                skeleton, arrival = self._hist[-1]
                step = True
        if step:
            cmd = self.pipeline.step(skeleton)
            if self._last_fed_t is not None:
                self._fed_dt.append(skeleton.t - self._last_fed_t)
            self._last_fed_t = skeleton.t
            self._follow_step_rate()
            if self._t_step is not None:
                self._step_intervals.append(now - self._t_step)
            self._t_step = now
        else:
            cmd = self.pipeline.hold(now)
        if not np.all(np.isfinite(cmd.q)) or cmd.q.shape != self._q_out.shape:
            self.counters["bad_pipeline_output"] += 1
            return self._own(now, self._q_out), None
        if self._blend_pending:
            self._blend = Blend(self._q_out.copy(), now, self.settings.resume_ramp_s)
            self._blend_pending = False
        if self._blend is not None:
            dt = now - self._t_out if self._t_out is not None else self.period_s
            q = self._blend.apply(np.asarray(cmd.q), now, self._q_out, dt, self._v_max)
            if self._blend.finished:
                self._blend = None
            self._from_pipeline = False
            return dataclasses.replace(cmd, t=now, q=q), (self._origin if fresh else None)
        self._from_pipeline = True
        return dataclasses.replace(cmd, t=now), (self._origin if fresh else None)

    def _follow_step_rate(self) -> None:
        """With ``skeleton="hold"`` the pipeline is stepped once per fresh frame, so its moving averages
        (windows in samples, sized for ``stream_rate_hz``) would span a longer time for a slower source (a
        camera whose pose model keeps 6 frames a second) and a shorter one for a faster. Every
        :data:`STEP_RATE_FRAMES` frames, when the frames' own rate (the median of their intervals) differs
        from the one the pipeline assumes by more than :data:`STEP_RATE_TOLERANCE`, the windows are re-sized
        to it (``Pipeline.set_step_rate``)."""
        self._fed_count += 1
        if self.settings.skeleton != "hold" or len(self._fed_dt) < STEP_RATE_FRAMES:
            return
        if self._fed_count % STEP_RATE_FRAMES:
            return
        set_rate = getattr(self.pipeline, "set_step_rate", None)
        current = getattr(self.pipeline, "stream_rate_hz", None)
        dt = float(np.median(self._fed_dt))
        if set_rate is None or current is None or not dt > 0:
            return
        rate = 1.0 / dt
        if abs(rate / current - 1.0) > STEP_RATE_TOLERANCE:
            set_rate(rate)
            self.counters["step_rate_changes"] += 1

    def _own(self, now: float, q: FloatArray) -> JointCommand:
        self._from_pipeline = False
        return JointCommand(t=now, q=q, held=True)

    def _hold(self, now: float) -> JointCommand:
        if self._from_pipeline:
            cmd = self.pipeline.hold(now)
            if np.all(np.isfinite(cmd.q)) and cmd.q.shape == self._q_out.shape:
                return dataclasses.replace(cmd, t=now, held=True)
        return self._own(now, self._q_out)

    def _begin_end(self, now: float, reason: str) -> None:
        self._end_reason = reason
        self.control = ControlState.OFF
        self._end_ramp = Ramp.plan(self._q_out, self._standing, now, self._v_max, self.settings.safe_ramp_s)

    def _send(self, cmd: JointCommand, t_arrival: float | None) -> None:
        if self.settings.velocity_guard and self._t_out is not None:
            q = np.asarray(cmd.q)
            q_lim = limit_step(self._q_out, q, self._v_max, cmd.t - self._t_out)
            if not np.array_equal(q_lim, q):
                self.counters["velocity_clamped"] += 1
                cmd = dataclasses.replace(cmd, q=q_lim)
        for sink, exc in send_all(self.sinks, cmd, t_arrival):
            self.counters["sink_errors"] += 1
            if self.counters["sink_errors"] == 1:
                log.warning("sink %r: %s", sink, exc)
        self._q_out = np.array(cmd.q, dtype=np.float64)
        self._t_out = cmd.t
        self.last_command = cmd
        self.counters["sent"] += 1

    # -------------------------------------------------------------------------------------------------- stats

    def stats(self) -> dict[str, Any]:
        """Statistics of the run so far (all times in ms): ticks, missed ticks, period, jitter, compute time
        and the latency from skeleton arrival to bytes written (p50/p99/max over every sink with a
        ``write_log``), plus the source's counters, commands and the end reason; ``operator``: the seconds
        with an operator, the changes of operator and their ids; from a camera or video source also
        ``pose_ms`` and ``camera_to_wire_ms`` (:func:`kinemimic.runtime.latency.camera_latency`). Ready for
        ``json.dump``."""
        out: dict[str, Any] = {"rate_hz": self.settings.rate_hz}
        out.update(self.loop_stats.as_dict())
        latencies: list[float] = []
        sinks = []
        for sink in self.sinks:
            wl = getattr(sink, "write_log", None)
            entry: dict[str, Any] = {"sink": type(sink).__name__}
            if isinstance(wl, WriteLog):
                lat = wl.latencies()
                latencies.extend(lat)
                entry.update(writes=wl.writes, latency_ms=summary_ms(lat))
            dropped = getattr(sink, "dropped", None)
            if dropped is not None:
                entry["dropped"] = dropped
            sinks.append(entry)
        out["latency_ms"] = summary_ms(latencies)
        out["sinks"] = sinks
        try:
            out["source"] = self.source.stats()
        except Exception:  # a stats failure must not hide the others
            out["source"] = None
        out["frames"] = self.counters["frames"]
        out["operator_frames"] = self.counters["operator_frames"]
        out["commands"] = self.counters["commands"]
        out["unknown_commands"] = self.counters["unknown_commands"]
        out["sink_errors"] = self.counters["sink_errors"]
        out["bad_pipeline_output"] = self.counters["bad_pipeline_output"]
        out["velocity_clamped"] = self.counters["velocity_clamped"]
        rate = getattr(self.pipeline, "stream_rate_hz", None)
        out["step_rate_hz"] = round(float(rate), 2) if rate is not None else None
        out["step_rate_changes"] = self.counters["step_rate_changes"]
        out["operator_events"] = [dataclasses.asdict(e) for e in self.operator.events]
        took = operator_time(self.operator.history, self._t0, self._t_last_tick)
        out["operator"] = {"seconds": round(took.seconds, 3), "changes": took.changes, "ids": list(took.ids)}
        out.update(camera_latency(out["source"], latencies, self.pipeline, self._step_intervals))
        out["end_reason"] = self._end_reason
        out["realtime"] = self.realtime
        return out
