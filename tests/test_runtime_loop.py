"""The 50 Hz loop on a fake clock: deadlines, overruns, hold/interpolate, commands, watchdog, safe endings.

Every timeline here is explicit and runs on :class:`FakeClock` (no real sleeps); the only real threads are the
ones under test (the threaded sink, the file replay, the keyboard reader), polled with deadlines.
"""

from __future__ import annotations

import io
import json
import math
import queue
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from kinemimic.errors import ConfigError, KinemimicError, LinkError
from kinemimic.motion import JointCommand
from kinemimic.runtime import (
    ControlState,
    FakeClock,
    KeyboardCommands,
    ListSink,
    MonotonicClock,
    NullSink,
    OperatorSettings,
    Ramp,
    Runtime,
    RuntimeSettings,
    ThreadedSink,
    apply_command,
)
from kinemimic.runtime.commands import command_for_key
from kinemimic.runtime.watchdog import cosine_ease, limit_step, ramp_duration
from kinemimic.skeleton import N_JOINTS, TRACKED, Joint, Skeleton, SkeletonSequence
from kinemimic.sources.live import (
    ComposedSource,
    FileSource,
    ScriptedSource,
    parse_source,
)

N = 3
STANDING = np.array([0.1, -0.2, 0.0])
V_MAX = np.array([2.0, 2.0, 1.0])  # rad/s
POSE = np.array([0.9, -1.1, 0.6])  # what the fake pipeline commands for a still person
P = 0.02  # the 50 Hz period (s)


# ------------------------------------------------------------------------------------------------------------
# Fakes.


def skel(t: float, value: float = 0.0, body_id: int = 1) -> Skeleton:
    """A tracked skeleton whose HipCenter x carries ``value`` (the fake pipeline reads it back)."""
    p = np.zeros((N_JOINTS, 3))
    p[:, 1] = np.linspace(-1.0, 0.8, N_JOINTS)
    p[Joint.HIP_CENTER, 0] = value
    return Skeleton(t, p, np.full(N_JOINTS, TRACKED, np.int8), body_id)


class FakePipeline:
    """``step`` commands ``POSE + value`` (value: HipCenter x of the skeleton); ``hold`` re-emits the last
    one.

    ``cost_s`` advances the fake clock at each step (compute time); ``on_step`` may raise or spend time.
    """

    def __init__(self, clock: FakeClock | None = None, cost_s: float = 0.0) -> None:
        self.robot = SimpleNamespace(
            n=N, standing_q=STANDING.copy(), max_velocity_rad_s=V_MAX.copy(), joint_names=("a", "b", "c")
        )
        self.mode = "show"
        self.clock = clock
        self.cost_s = cost_s
        self.steps: list[Skeleton] = []
        self.holds = 0
        self.resets = 0
        self.on_step = None
        self._last: JointCommand | None = None

    def step(self, skeleton: Skeleton) -> JointCommand:
        self.steps.append(skeleton)
        if self.on_step is not None:
            self.on_step(len(self.steps))
        if self.clock is not None and self.cost_s:
            self.clock.advance(self.cost_s)
        q = POSE + skeleton.positions[Joint.HIP_CENTER, 0]
        if self.mode == "mirror":
            q = q[::-1].copy()
        self._last = JointCommand(t=skeleton.t, q=q)
        return self._last

    def hold(self, t: float) -> JointCommand:
        self.holds += 1
        assert self._last is not None, "hold before any step"
        return JointCommand(t=t, q=self._last.q, held=True)

    def reset(self) -> None:
        self.resets += 1


def frames_at(times, value=lambda t: 0.0, body_id: int = 1):
    return [(t, [skel(t, value(t), body_id)]) for t in times]


def make(
    frames,
    *,
    clock: FakeClock | None = None,
    settings: RuntimeSettings | None = None,
    cost_s: float = 0.0,
    policy: str = "first",
):
    clock = clock or FakeClock()
    settings = settings or RuntimeSettings(operator=OperatorSettings(policy=policy))
    pipe = FakePipeline(clock, cost_s)
    sink = ListSink(clock)
    src = ScriptedSource(frames, clock)
    rt = Runtime(pipe, src, [sink], clock, settings)
    return rt, pipe, sink, src, clock


def max_speed(sink: ListSink) -> np.ndarray:
    """Per-joint peak |dq/dt| (rad/s) over the commands sent."""
    q, t = sink.q, sink.t
    return np.max(np.abs(np.diff(q, axis=0)) / np.diff(t)[:, None], axis=0)


def at(sink: ListSink, t: float) -> JointCommand:
    """The command of the tick at time ``t`` (to within half a period)."""
    i = int(np.argmin(np.abs(sink.t - t)))
    assert abs(sink.t[i] - t) < P / 2, f"no tick near {t}"
    return sink.commands[i]


# ------------------------------------------------------------------------------------------------------------
# Deadlines.


def test_ticks_on_absolute_deadlines_do_not_drift() -> None:
    # 5 ms of compute per fresh frame: a loop that slept a period after its work would drift by 5 ms a frame.
    rt, pipe, sink, _, clock = make(frames_at(np.arange(0, 3.0, 0.04)), cost_s=0.005)
    res = rt.run(duration_s=2.0)
    assert res.reason == "duration"
    t = sink.t
    k = np.round(t / P)
    np.testing.assert_allclose(t, k * P, atol=1e-9)  # every tick starts exactly on its deadline
    assert np.all(np.diff(k) == 1)  # and none is skipped
    assert k[0] == 0 and t[-1] >= 2.0
    st = rt.stats()
    assert st["missed_ticks"] == 0
    assert st["jitter_ms"]["max"] == pytest.approx(0.0, abs=1e-6)
    assert st["compute_ms"]["max"] == pytest.approx(5.0, abs=1e-6)
    assert st["period_ms"]["p50"] == pytest.approx(20.0, abs=1e-6)
    assert clock.sleeps > 0


def test_overrun_counts_missed_ticks_and_skips_without_catching_up() -> None:
    rt, pipe, sink, _, clock = make(frames_at(np.arange(0, 2.0, 0.02)))

    def slow(n: int) -> None:
        if n == 20:  # this tick takes 50 ms: 2.5 periods
            clock.advance(0.05)

    pipe.on_step = slow
    rt.run(duration_s=1.0)
    st = rt.stats()
    assert st["missed_ticks"] == 2
    t = sink.t
    gaps = np.round(np.diff(t) / P).astype(int)
    assert sorted(set(gaps)) == [1, 3]  # one gap of three periods, no burst of catch-up ticks
    assert list(gaps).count(3) == 1
    np.testing.assert_allclose(t, np.round(t / P) * P, atol=1e-9)  # still on the grid afterwards


def test_latest_frame_is_used_when_several_arrive_between_ticks() -> None:
    times = [0.0, 0.005, 0.010, 0.015]  # four frames within one period
    rt, pipe, sink, _, _ = make(frames_at(times, value=lambda t: t * 10))
    rt.run(duration_s=0.1)
    stepped = [round(s.positions[Joint.HIP_CENTER, 0], 6) for s in pipe.steps]
    assert stepped[:2] == [0.0, 0.15]  # tick 0 sees frame 0; tick 1 (t = 20 ms) the newest of the rest


# ------------------------------------------------------------------------------------------------------------
# Hold and interpolate.


def test_hold_mode_steps_once_per_frame_and_holds_between() -> None:
    times = np.arange(0.0, 1.0, 0.04)  # 25 Hz
    rt, pipe, sink, _, _ = make(frames_at(times, value=lambda t: 0.1 * t))
    rt.run(duration_s=1.0)
    assert len(pipe.steps) == len(times)  # each frame stepped exactly once ...
    assert pipe.holds >= len(times) - 2  # ... and held on the tick in between (each frame used twice)
    fresh = [a for a in sink.arrivals if a is not None]
    assert len(fresh) == len(times)  # latency is attributed to the tick each frame first drove
    np.testing.assert_allclose(sorted(fresh), times)


def test_interpolate_blends_the_last_two_frames_by_time() -> None:
    times = np.arange(0.0, 3.0, 0.04)
    s = RuntimeSettings(skeleton="interpolate", operator=OperatorSettings(policy="first"))
    rt, pipe, sink, _, _ = make(frames_at(times, value=lambda t: 0.5 * t), settings=s)
    rt.run(duration_s=2.5)
    ts = np.array([x.t for x in pipe.steps])
    vals = np.array([x.positions[Joint.HIP_CENTER, 0] for x in pipe.steps])
    np.testing.assert_allclose(vals, 0.5 * ts, atol=1e-9)  # the blend is linear in time between two frames
    assert np.all(np.diff(ts) > 0)  # never the same instant twice
    mid = ts[(ts > 0.2) & (ts < 2.3)]
    np.testing.assert_allclose(np.diff(mid), P, atol=1e-9)  # a new blended skeleton at every tick
    # One frame interval behind: at tick time 2.0 s the skeleton shown is that of 1.96 s (once the initial
    # blend in from the standing pose is over).
    assert at(sink, 2.0).q[0] == pytest.approx(POSE[0] + 0.5 * 1.96, abs=1e-9)
    assert np.all(max_speed(sink) <= V_MAX + 1e-9)


# ------------------------------------------------------------------------------------------------------------
# Watchdog.


def test_watchdog_holds_then_ramps_to_standing_then_resumes_smoothly() -> None:
    times = np.concatenate([np.arange(0.0, 1.5, 0.04), np.arange(6.0, 9.0, 0.04)])
    rt, pipe, sink, _, _ = make(frames_at(times))
    rt.run(duration_s=8.5)
    last_frame = times[times < 1.5][-1]
    # Imitating (once blended in from the standing start), then the same pose held 0.5-2 s without a skeleton.
    np.testing.assert_allclose(at(sink, 1.4).q, POSE, atol=1e-9)
    for t in (last_frame + 0.6, last_frame + 1.9):
        c = at(sink, t)
        assert c.held
        np.testing.assert_allclose(c.q, POSE, atol=1e-9)
    # After 2 s: a smooth ramp to the safe standing pose, there by 2 s + its duration, then standing.
    dur = ramp_duration(POSE, STANDING, V_MAX, 1.5)
    t_ramp = last_frame + 2.0
    mid = at(sink, t_ramp + dur / 2).q
    assert np.all(np.abs(mid - (POSE + STANDING) / 2) < 0.05)
    np.testing.assert_allclose(at(sink, t_ramp + dur + 0.1).q, STANDING, atol=1e-9)
    np.testing.assert_allclose(at(sink, 5.9).q, STANDING, atol=1e-9)
    # The skeleton returns at 6 s: no jump, a blend back to the pipeline's pose.
    assert np.all(np.abs(at(sink, 6.02).q - STANDING) < 0.1)
    np.testing.assert_allclose(at(sink, 7.5).q, POSE, atol=1e-9)
    assert pipe.resets >= 2  # at the first operator and after the long loss
    assert np.all(max_speed(sink) <= V_MAX + 1e-9)


def test_short_gaps_hold_without_ramping() -> None:
    times = np.concatenate([np.arange(0.0, 1.5, 0.04), np.arange(1.8, 3.0, 0.04)])  # a 0.34 s gap
    rt, pipe, sink, _, _ = make(frames_at(times))
    rt.run(duration_s=2.5)
    during = sink.q[(sink.t > 1.2) & (sink.t < 2.5)]
    np.testing.assert_allclose(during, np.broadcast_to(POSE, during.shape), atol=1e-9)
    assert pipe.resets == 1


# ------------------------------------------------------------------------------------------------------------
# Commands.


def test_command_state_machine() -> None:
    R, S, O = ControlState.RUNNING, ControlState.STOPPED, ControlState.OFF
    assert apply_command(R, "stop").state is S
    e = apply_command(S, "start")
    assert e.state is R and e.resume
    assert not apply_command(R, "start").resume
    assert apply_command(R, "off").state is O
    assert apply_command(O, "start").state is O  # off is final
    assert apply_command(S, "switch_operator").switch_operator
    assert apply_command(R, "mirror_mode").mode == "mirror"
    assert apply_command(R, "show_mode").mode == "show"
    assert not apply_command(R, "dance").known
    assert [command_for_key(k) for k in "sgonmvx"] == [
        "stop",
        "start",
        "off",
        "switch_operator",
        "mirror_mode",
        "show_mode",
        None,
    ]
    assert command_for_key(" switch_operator\n") == "switch_operator"
    assert command_for_key("") is None


class CommandAt:
    """A sink that pushes command ids into the runtime once the fake clock passes given times (the loop reads
    them at the next tick)."""

    def __init__(self, rt: Runtime, clock: FakeClock, schedule: list[tuple[float, str]]) -> None:
        self.rt, self.clock, self.schedule = rt, clock, sorted(schedule)
        rt.sinks.append(self)

    def send(self, cmd: JointCommand, t_arrival: float | None) -> None:
        while self.schedule and self.clock.now() >= self.schedule[0][0] - 1e-9:
            self.rt.command(self.schedule.pop(0)[1])

    def close(self) -> None:
        pass


def test_stop_holds_the_pose_and_start_resumes_smoothly() -> None:
    # The person moves (value jumps at 1.5 s) while the robot is stopped.
    times = np.arange(0.0, 4.0, 0.04)
    rt, pipe, sink, _, clock = make(frames_at(times, value=lambda t: 0.0 if t < 1.5 else 0.8))
    CommandAt(rt, clock, [(1.0, "stop"), (2.0, "start")])
    rt.run(duration_s=3.5)
    stopped = sink.q[(sink.t > 1.05) & (sink.t < 2.0)]
    np.testing.assert_allclose(stopped, np.broadcast_to(POSE, stopped.shape), atol=1e-9)
    assert all(c.held for c, t in zip(sink.commands, sink.t, strict=True) if 1.05 < t < 2.0)
    np.testing.assert_allclose(at(sink, 3.4).q, POSE + 0.8, atol=1e-9)
    assert np.all(max_speed(sink) <= V_MAX + 1e-9)  # the resume is a blend, not a jump of 0.8 rad


def test_off_ramps_to_the_safe_pose_and_ends_the_run() -> None:
    rt, pipe, sink, _, clock = make(frames_at(np.arange(0.0, 10.0, 0.04)))
    CommandAt(rt, clock, [(1.0, "off")])
    res = rt.run()
    assert res.reason == "off"
    np.testing.assert_allclose(sink.q[-1], STANDING, atol=1e-12)
    after = sink.q[sink.t >= 1.0]
    d = np.linalg.norm(after - STANDING, axis=1)
    assert np.all(np.diff(d) <= 1e-12)  # straight there, never away
    assert res.duration_s == pytest.approx(1.0 + ramp_duration(POSE, STANDING, V_MAX, 1.5), abs=0.05)
    assert np.all(max_speed(sink) <= V_MAX + 1e-9)
    assert sink.closed and rt.source.closed  # type: ignore[attr-defined]


def test_ctrl_c_ends_in_the_safe_pose() -> None:
    rt, pipe, sink, _, _ = make(frames_at(np.arange(0.0, 10.0, 0.04)))

    def interrupt(n: int) -> None:
        if n == 30:
            raise KeyboardInterrupt

    pipe.on_step = interrupt
    res = rt.run()
    assert res.reason == "interrupted"
    np.testing.assert_allclose(sink.q[-1], STANDING, atol=1e-12)
    assert np.all(max_speed(sink) <= V_MAX + 1e-9)
    assert sink.closed


def test_a_second_ctrl_c_aborts_the_final_ramp() -> None:
    clock = FakeClock()
    rt, pipe, sink, _, _ = make(frames_at(np.arange(0.0, 10.0, 0.04)), clock=clock)

    class Interrupting(ListSink):
        def send(self, cmd, t_arrival):
            super().send(cmd, t_arrival)
            if len(self.commands) in (20, 30):
                raise KeyboardInterrupt

    s2 = Interrupting(clock)
    rt.sinks.append(s2)
    with pytest.raises(KeyboardInterrupt):
        rt.run()
    assert s2.closed and sink.closed


def test_stop_from_another_thread_ends_in_the_safe_pose() -> None:
    rt, pipe, sink, _, clock = make(frames_at(np.arange(0.0, 10.0, 0.04)))
    pipe.on_step = lambda n: rt.stop() if n == 10 else None
    res = rt.run()
    assert res.reason == "stop"
    np.testing.assert_allclose(sink.q[-1], STANDING, atol=1e-12)


def test_mode_commands_set_the_pipeline_mode_with_a_smooth_switch() -> None:
    rt, pipe, sink, _, clock = make(frames_at(np.arange(0.0, 4.0, 0.04)))
    CommandAt(rt, clock, [(1.0, "mirror_mode"), (2.5, "show_mode")])
    rt.run(duration_s=3.9)
    np.testing.assert_allclose(at(sink, 2.4).q, POSE[::-1], atol=1e-9)
    np.testing.assert_allclose(at(sink, 3.8).q, POSE, atol=1e-9)
    assert pipe.mode == "show"
    assert np.all(max_speed(sink) <= V_MAX + 1e-9)


def test_switch_operator_releases_control_and_the_watchdog_holds() -> None:
    times = np.arange(0.0, 5.0, 0.04)
    clock = FakeClock()

    # Two people; body 1 raises a hand from the start, body 2 from 2 s on.
    def bodies(t):
        a = skel(t, 0.0, 1)
        b = skel(t, 0.3, 2)
        out = []
        for s, up in ((a, True), (b, t >= 2.0)):
            p = s.positions.copy()
            if up:
                p[Joint.HAND_RIGHT, 1] = p[Joint.HEAD, 1] + 0.3
            out.append(Skeleton(t, p, s.state, s.body_id))
        return out

    frames = [(t, bodies(t)) for t in times]
    rt, pipe, sink, _, _ = make(frames, clock=clock, policy="raise_hand")
    CommandAt(rt, clock, [(1.5, "switch_operator")])
    rt.run(duration_s=4.5)
    ev = [(e.kind, e.body_id, e.reason) for e in rt.operator.events]
    assert ev[0] == ("acquired", 1, "raised_hand")
    assert ("released", 1, "switch") in ev
    # After the switch, body 1 still has its hand up, body 2 raises at 2 s: body 1 was up first after the
    # switch, so it takes control again 0.5 s after the switch.
    acquired = [e for e in rt.operator.events if e.kind == "acquired"]
    assert acquired[1].body_id == 1
    assert acquired[1].t == pytest.approx(1.5 + 0.04 + 0.5, abs=0.05)
    # Between the switch and the new operator nothing drove the robot: it held the pose.
    held = [c for c, t in zip(sink.commands, sink.t, strict=True) if 1.55 < t < 2.0]
    assert held and all(c.held for c in held)


# ------------------------------------------------------------------------------------------------------------
# Endings, robustness, statistics.


def test_source_end_finishes_the_run_in_the_safe_pose() -> None:
    rt, pipe, sink, src, _ = make(frames_at(np.arange(0.0, 1.0, 0.04)))
    res = rt.run()
    assert res.reason == "source_ended"
    assert src.done and src.closed
    np.testing.assert_allclose(sink.q[-1], STANDING, atol=1e-12)
    assert sink.t[-1] > 1.0 + 0.5  # after the hold threshold, not at the last frame


def test_before_any_operator_the_robot_stands() -> None:
    rt, pipe, sink, _, _ = make([], policy="raise_hand")
    rt.run(duration_s=0.5)
    np.testing.assert_allclose(sink.q, np.broadcast_to(STANDING, sink.q.shape), atol=1e-12)
    assert not pipe.steps


def test_bad_pipeline_output_is_never_sent() -> None:
    rt, pipe, sink, _, _ = make(frames_at(np.arange(0.0, 2.0, 0.04)))
    real_step = pipe.step

    def nan_step(s):
        c = real_step(s)
        return JointCommand(c.t, np.full(N, np.nan)) if 0.5 < s.t < 0.7 else c

    pipe.step = nan_step  # type: ignore[method-assign]
    rt.run(duration_s=1.0)
    assert np.all(np.isfinite(sink.q))
    assert rt.stats()["bad_pipeline_output"] > 0


def test_a_failing_sink_does_not_stop_the_loop() -> None:
    clock = FakeClock()
    rt, pipe, sink, _, _ = make(frames_at(np.arange(0.0, 2.0, 0.04)), clock=clock)

    class Broken:
        def send(self, cmd, t_arrival):
            raise LinkError("/dev/ttyUSB0: gone")

        def close(self):
            pass

    rt.sinks.insert(0, Broken())
    res = rt.run(duration_s=1.0)
    assert res.reason == "duration"
    assert rt.stats()["sink_errors"] == len(sink.commands)


def test_stats_are_json_in_ms() -> None:
    rt, pipe, sink, _, _ = make(frames_at(np.arange(0.0, 2.0, 0.04)), cost_s=0.001)
    rt.run(duration_s=1.0)
    st = json.loads(json.dumps(rt.stats()))
    for key in ("ticks", "missed_ticks", "jitter_ms", "compute_ms", "latency_ms", "period_ms", "source"):
        assert key in st
    assert st["ticks"] == len(sink.commands)
    assert st["latency_ms"]["n"] == len(pipe.steps)
    # Frames are scripted to arrive exactly at tick times; each tick's 1 ms of compute is its latency.
    assert st["latency_ms"]["p50"] == pytest.approx(1.0, abs=1e-6)
    assert st["end_reason"] == "duration"


def test_the_velocity_guard_clips_a_jumping_pipeline() -> None:
    # The person "teleports" at 1.5 s: the pipeline's command jumps by 1.5 rad in one tick.
    rt, pipe, sink, _, _ = make(frames_at(np.arange(0.0, 4.0, 0.04), value=lambda t: 1.5 * (t >= 1.5)))
    rt.run(duration_s=3.5)
    assert np.all(max_speed(sink) <= V_MAX + 1e-9)
    assert rt.stats()["velocity_clamped"] > 0
    # It gets there at the limit: the slowest joint (1 rad/s) needs 1.5 s for the 1.5 rad.
    assert not np.allclose(at(sink, 2.8).q, POSE + 1.5)
    np.testing.assert_allclose(at(sink, 3.2).q, POSE + 1.5, atol=1e-9)


def test_the_safe_pose_includes_the_pipelines_calibration() -> None:
    rt, pipe, sink, _, _ = make(frames_at(np.arange(0.0, 1.0, 0.04)))
    pipe.calibration = np.array([0.05, 0.0, -0.02])  # type: ignore[attr-defined]
    rt2 = Runtime(pipe, ScriptedSource([], rt.clock), [sink], rt.clock)
    np.testing.assert_allclose(rt2.safe_q, STANDING + [0.05, 0.0, -0.02])
    res = rt2.run()
    assert res.reason == "source_ended"
    np.testing.assert_allclose(sink.q[0], rt2.safe_q)
    np.testing.assert_allclose(sink.q[-1], rt2.safe_q)


def test_a_dead_source_thread_ends_the_run_safely() -> None:
    from kinemimic.sources.base import ThreadedSource

    class Dying(ThreadedSource):
        name = "dying"

        def _produce(self) -> None:
            self._publish([skel(0.0)], 0.0)
            raise OSError("device unplugged")

    clock = FakeClock()
    src = Dying(clock)
    pipe = FakePipeline(clock)
    sink = ListSink(clock)
    src.start()
    deadline = time.monotonic() + 5.0
    while not src.done and time.monotonic() < deadline:
        time.sleep(0.002)
    rt = Runtime(pipe, src, [sink], clock, RuntimeSettings(operator=OperatorSettings(policy="first")))
    res = rt.run()
    assert res.reason == "source_ended"
    assert rt.stats()["source"]["failed"] == "OSError('device unplugged')"
    assert rt.stats()["source"]["errors"] == {"OSError": 1}
    np.testing.assert_allclose(sink.q[-1], STANDING)


def test_settings_are_validated() -> None:
    with pytest.raises(ConfigError, match="skeleton"):
        RuntimeSettings(skeleton="extrapolate")
    with pytest.raises(ConfigError, match="rate_hz"):
        RuntimeSettings(rate_hz=0)
    with pytest.raises(ConfigError, match="hold_after_s"):
        RuntimeSettings(hold_after_s=3.0, safe_after_s=2.0)
    with pytest.raises(ConfigError, match="realtime_priority"):
        RuntimeSettings(realtime_priority=120)
    rt, *_ = make([])
    with pytest.raises(ConfigError, match="duration"):
        rt.run(duration_s=-1.0)
    rt.run(duration_s=0.1)
    with pytest.raises(KinemimicError, match="runs once"):
        rt.run(duration_s=0.1)


def test_ramps_respect_velocity_limits() -> None:
    q0, q1 = np.array([2.0, -2.0, 0.5]), STANDING
    r = Ramp.plan(q0, q1, 10.0, V_MAX, 0.2)
    assert r.duration_s >= math.pi * 1.9 / (2 * 2.0)  # the 1.9 rad joint at 2 rad/s sets the duration
    ts = np.arange(10.0, 10.0 + r.duration_s + 0.1, 0.001)
    qs = np.array([r.at(t) for t in ts])
    assert np.all(np.abs(np.diff(qs, axis=0)) / 0.001 <= V_MAX + 1e-6)
    np.testing.assert_allclose(qs[0], q0)
    np.testing.assert_allclose(qs[-1], q1)
    assert cosine_ease(-1) == 0 and cosine_ease(0.5) == pytest.approx(0.5) and cosine_ease(2) == 1
    np.testing.assert_allclose(limit_step(np.zeros(3), np.array([1.0, -1.0, 0.001]), V_MAX, 0.02), [0.04, -0.04, 0.001])


# ------------------------------------------------------------------------------------------------------------
# Clocks and sinks (real threads where the thread is what is tested; no timing assertions).


def test_fake_clock() -> None:
    c = FakeClock(5.0)
    c.sleep_until(4.0)
    assert c.now() == 5.0 and c.sleeps == 0
    c.sleep_until(6.5)
    assert c.now() == 6.5 and c.sleeps == 1
    c.advance(0.5)
    assert c.now() == 7.0
    with pytest.raises(ValueError):
        c.advance(-1)


def test_monotonic_clock_never_returns_early() -> None:
    c = MonotonicClock()
    for dt in (0.0, 0.0005, 0.003):
        target = c.now() + dt
        c.sleep_until(target)
        assert c.now() >= target


def test_null_sink_records_writes() -> None:
    clock = FakeClock(1.0)
    s = NullSink(clock)
    s.send(JointCommand(1.0, np.zeros(3)), 0.75)
    s.send(JointCommand(1.0, np.zeros(3)), None)
    assert s.write_log.writes == 2 and s.write_log.latencies() == [0.25]


def test_threaded_sink_never_blocks_and_writes_the_last_command() -> None:
    gate = threading.Event()

    class SlowWriter:
        def __init__(self):
            self.written: list[float] = []
            self.closed = False

        def write(self, cmd):
            gate.wait(5.0)
            self.written.append(float(cmd.q[0]))

        def close(self):
            self.closed = True

    w = SlowWriter()
    sink = ThreadedSink(w, MonotonicClock(), maxsize=2)
    for i in range(50):  # the writer is stuck: send must still return at once
        sink.send(JointCommand(0.0, np.array([float(i)])), None)
    assert sink.dropped >= 50 - 3
    gate.set()
    sink.close()
    assert w.closed
    assert w.written[-1] == 49.0  # the newest command is the one that gets written
    assert len(w.written) + sink.dropped == 50
    assert sink.write_log.writes == len(w.written)


def test_threaded_sink_counts_writer_errors_and_goes_on() -> None:
    class Flaky:
        def __init__(self):
            self.n = 0

        def write(self, cmd):
            self.n += 1
            if self.n == 1:
                raise LinkError("link dropped")

        def close(self):
            pass

    sink = ThreadedSink(Flaky(), MonotonicClock(), maxsize=8)
    for i in range(3):
        sink.send(JointCommand(0.0, np.array([float(i)])), None)
    sink.close()
    assert sink.errors == 1 and sink.write_log.writes == 2


def test_keyboard_commands_from_a_stream() -> None:
    q: queue.Queue[str] = queue.Queue()
    echoed = []
    lines = io.StringIO("s\n\ng\nnonsense\nn\nmirror_mode\nv\no\n")
    kb = KeyboardCommands(q, lines, on_command=echoed.append)
    kb.start()
    deadline = time.monotonic() + 5.0
    while q.qsize() < 6 and time.monotonic() < deadline:
        time.sleep(0.005)
    kb.close()
    got = [q.get_nowait() for _ in range(q.qsize())]
    assert got == ["stop", "start", "switch_operator", "mirror_mode", "show_mode", "off"]
    assert echoed == got and kb.keys_ignored == 1


def test_keyboard_reads_single_keys_from_a_terminal() -> None:
    pty = pytest.importorskip("pty")
    import os
    import termios

    master, slave = pty.openpty()
    try:
        before = termios.tcgetattr(slave)
        q: queue.Queue[str] = queue.Queue()
        kb = KeyboardCommands(q, fd=slave).start()
        deadline = time.monotonic() + 5.0
        while termios.tcgetattr(slave)[3] & termios.ICANON and time.monotonic() < deadline:
            time.sleep(0.002)  # wait for cbreak mode: keys then arrive without Enter
        os.write(master, b"sxn")
        while q.qsize() < 2 and time.monotonic() < deadline:
            time.sleep(0.002)
        kb.close()
        assert [q.get_nowait() for _ in range(q.qsize())] == ["stop", "switch_operator"]
        assert kb.keys_ignored == 1
        assert termios.tcgetattr(slave) == before  # the terminal is restored
    finally:
        os.close(master)
        os.close(slave)


def test_keyboard_needs_a_tty(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("sys.stdin", io.StringIO(""))
    assert KeyboardCommands.for_stdin(queue.Queue()) is None


# ------------------------------------------------------------------------------------------------------------
# File replay and spec strings.


def _short_sequence(n: int = 30, fps: float = 30.0, body_id: int = 0) -> SkeletonSequence:
    t = np.arange(n) / fps
    p = np.zeros((n, N_JOINTS, 3))
    p[:, :, 1] = np.linspace(-1.0, 0.8, N_JOINTS)
    p[:, Joint.HIP_CENTER, 0] = np.arange(n)
    return SkeletonSequence(t, p, np.full((n, N_JOINTS), TRACKED, np.int8), {"fps": fps}, body_id)


def _drain_until(src, n: int, timeout_s: float = 10.0) -> list:
    got = []
    deadline = time.monotonic() + timeout_s
    while len(got) < n and time.monotonic() < deadline:
        f = src.get()
        if f is None:
            if src.done and src.get() is None:
                break
            time.sleep(0.002)
            continue
        got.append(f)
    return got


def test_file_source_replays_in_order_and_loops() -> None:
    seq = _short_sequence(30)
    src = FileSource(seq, loop=True, speed=20.0, body_id=7, queue_frames=64)
    src.start()
    frames = _drain_until(src, 70)
    src.close()
    assert len(frames) == 70
    idx = [int(f.bodies[0].positions[Joint.HIP_CENTER, 0]) for f in frames]
    assert idx[:30] == list(range(30)) and idx[30:60] == list(range(30))  # looped
    assert all(f.bodies[0].body_id == 7 for f in frames)
    t = np.array([f.bodies[0].t for f in frames])
    assert np.all(np.diff(t) > 0)  # playback time keeps increasing across loops
    arr = np.array([f.t_arrival for f in frames])
    assert np.all(np.diff(arr) >= 0)
    assert src.stats()["frames"] >= 70 and src.latest() is not None


def test_file_source_ends_without_loop() -> None:
    src = FileSource(_short_sequence(10), speed=50.0, queue_frames=16)
    src.start()
    frames = _drain_until(src, 100)
    deadline = time.monotonic() + 5.0
    while not src.done and time.monotonic() < deadline:
        time.sleep(0.002)
    src.close()
    assert len(frames) == 10 and src.done and src.error is None


def test_composed_source_plays_two_bodies_side_by_side() -> None:
    a, b = _short_sequence(20), _short_sequence(10)
    src = ComposedSource([a, b], speed=20.0, queue_frames=64)
    src.start()
    frames = _drain_until(src, 20)
    src.close()
    assert len(frames) == 20
    assert [sorted(x.body_id for x in f.bodies) for f in frames[:5]] == [[1, 2]] * 5
    f = frames[3]
    one, two = sorted(f.bodies, key=lambda s: s.body_id)
    np.testing.assert_allclose(two.positions - one.positions, np.broadcast_to([1.2, 0, 0], (N_JOINTS, 3)))
    assert all(len(f.bodies) == 1 for f in frames[12:])  # the shorter recording has ended


def test_file_source_reads_a_real_recording(shared: Path) -> None:
    src = parse_source(f"file:{shared / 'data/msrc12/P2_2_12A_p09.csv'}?loop=1&speed=4")
    assert isinstance(src, FileSource) and src.loop and src.speed == 4.0
    src.close()


@pytest.mark.parametrize(
    "spec, match",
    [
        ("webcam:0", "expected KIND:TARGET"),
        ("file", "expected KIND:TARGET"),
        ("file:", "needs a target"),
        ("file:x.csv?loop=maybe", "loop"),
        ("file:x.csv?colour=red", "unknown option 'colour'"),
        ("file:x.csv?speed=-1", "speed"),
        ("camera:front", "device index"),
        ("udp:localhost:http", "port"),
        ("udp:127.0.0.1:70000", "out of range"),
    ],
)
def test_parse_source_errors_name_the_spec(spec: str, match: str) -> None:
    with pytest.raises(ConfigError, match=match) as ei:
        parse_source(spec)
    msg = str(ei.value)
    assert "\n" not in msg and repr(spec) in msg


def test_parse_source_file_errors_name_the_file(tmp_path: Path) -> None:
    from kinemimic.errors import InputFormatError

    with pytest.raises(InputFormatError, match="no such file"):
        parse_source(f"file:{tmp_path / 'missing.csv'}")


class RatedPipeline(FakePipeline):
    """A fake pipeline that assumes it is stepped at ``stream_rate_hz`` and records re-sizings."""

    def __init__(self, clock: FakeClock | None = None) -> None:
        super().__init__(clock)
        self.stream_rate_hz = 50.0
        self.rates: list[float] = []

    def set_step_rate(self, rate_hz: float) -> None:
        self.rates.append(rate_hz)
        self.stream_rate_hz = rate_hz


@pytest.mark.parametrize(("fps", "mode", "want"), [(6.0, "hold", 6.0), (30.0, "hold", 30.0), (50.0, "hold", None),
                                                   (6.0, "interpolate", None)])  # fmt: skip
def test_hold_mode_sizes_the_filters_for_the_frames_own_rate(fps: float, mode: str, want: float | None) -> None:
    """Stepped once per fresh frame, the pipeline is told the frames' rate once it differs from the one it
    assumes; frames at the loop's rate, or interpolated to it, change nothing."""
    clock = FakeClock()
    pipe = RatedPipeline(clock)
    sink = ListSink(clock)
    times = np.arange(0.0, 12.0, 1.0 / fps)
    settings = RuntimeSettings(skeleton=mode, operator=OperatorSettings(policy="first"))
    rt = Runtime(pipe, ScriptedSource(frames_at(times), clock), [sink], clock, settings)
    rt.run(duration_s=12.0)
    stats = rt.stats()
    if want is None:
        assert pipe.rates == [] and stats["step_rate_changes"] == 0
        assert stats["step_rate_hz"] == 50.0
    else:
        assert len(pipe.rates) == 1 and pipe.rates[0] == pytest.approx(want, rel=1e-6)
        assert stats["step_rate_changes"] == 1 and stats["step_rate_hz"] == pytest.approx(want, abs=0.01)
