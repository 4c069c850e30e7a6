"""Operator selection (paper §6.2): synthetic timelines, then scenes composed from real MSRC-12 recordings.

The real scenes: P2_1_1A_p12 is MSRC-12 gesture G1 "lift outstretched arms" (its .tagstream says so, and its
hands do rise above its head); P2_2_12A_p09 is G12 "kick", in which neither hand ever comes above the head;
P3_1_11_p01 is G11 "beat both", whose hands are above the head most of the time (a second raiser).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from kinemimic.motion import JointCommand
from kinemimic.runtime import (
    FakeClock,
    ListSink,
    OperatorSelector,
    OperatorSettings,
    Runtime,
    RuntimeSettings,
    hand_raised,
)
from kinemimic.skeleton import INFERRED, N_JOINTS, NOT_TRACKED, TRACKED, Joint, Skeleton, SkeletonSequence
from kinemimic.sources import load
from kinemimic.sources.live import ScriptedSource, compose_scene

J = Joint
MARGIN = OperatorSettings().margin_m
HOLD = OperatorSettings().raise_hold_s
TIMEOUT = OperatorSettings().lost_timeout_s


def person(t: float, body_id: int, hand_up: bool = False, x: float = 0.0) -> Skeleton:
    p = np.zeros((N_JOINTS, 3))
    p[:, 0] = x
    p[:, 2] = 2.5
    p[:, 1] = 0.0
    p[J.HEAD, 1] = 0.6
    p[J.SHOULDER_CENTER, 1] = 0.45
    for j in (J.HAND_LEFT, J.HAND_RIGHT, J.WRIST_LEFT, J.WRIST_RIGHT):
        p[j, 1] = -0.1
    if hand_up:
        p[J.HAND_LEFT, 1] = 0.6 + MARGIN + 0.1
    return Skeleton(t, p, np.full(N_JOINTS, TRACKED, np.int8), body_id)


def run_timeline(sel: OperatorSelector, times, bodies_at) -> list[int | None]:
    out = []
    for t in times:
        op = sel.update(bodies_at(t), t)
        out.append(None if op is None else op.body_id)
    return out


FPS = 30.0
T = np.arange(0.0, 10.0, 1.0 / FPS)


# ------------------------------------------------------------------------------------------------------------
# Synthetic.


def test_hand_raised_needs_the_margin_and_a_visible_head() -> None:
    s = person(0.0, 1)
    assert not hand_raised(s)
    p = s.positions.copy()
    p[J.HAND_RIGHT, 1] = p[J.HEAD, 1] + MARGIN / 2  # above the head, but within the margin
    assert not hand_raised(Skeleton(0, p, s.state))
    p[J.HAND_RIGHT, 1] = p[J.HEAD, 1] + MARGIN * 2
    assert hand_raised(Skeleton(0, p, s.state))
    st = s.state.copy()
    st[J.HEAD] = NOT_TRACKED
    assert not hand_raised(Skeleton(0, p, st))
    # A hand that is not tracked falls back to its wrist.
    st = s.state.copy()
    st[J.HAND_RIGHT] = NOT_TRACKED
    assert not hand_raised(Skeleton(0, p, st))
    p[J.WRIST_RIGHT, 1] = p[J.HEAD, 1] + MARGIN * 2
    assert hand_raised(Skeleton(0, p, st))
    st[J.WRIST_RIGHT] = INFERRED
    assert hand_raised(Skeleton(0, p, st))


def test_the_hand_must_stay_up_for_half_a_second() -> None:
    sel = OperatorSelector()

    # Body 2 raises for 0.4 s at 1 s (too short), then for good at 3 s; body 1 never.
    def bodies(t):
        up2 = (1.0 <= t < 1.4) or t >= 3.0
        return [person(t, 1), person(t, 2, up2, x=1.2)]

    ops = run_timeline(sel, T, bodies)
    first = T[[o is not None for o in ops].index(True)]
    assert first == pytest.approx(3.0 + HOLD, abs=1.0 / FPS + 1e-9)
    assert set(o for o in ops if o is not None) == {2}
    assert [e.kind for e in sel.events] == ["acquired"]


def test_the_operator_keeps_control_with_hands_down_and_others_are_ignored() -> None:
    sel = OperatorSelector()

    def bodies(t):
        return [person(t, 1, 1.0 <= t < 2.0), person(t, 2, t >= 3.0, x=1.2)]

    ops = run_timeline(sel, T, bodies)
    assert ops[int(2.0 * FPS) :] == [1] * (len(T) - int(2.0 * FPS))


def test_the_earliest_raise_wins() -> None:
    sel = OperatorSelector()

    def bodies(t):
        return [person(t, 1, t >= 1.2), person(t, 2, t >= 1.0, x=1.2)]

    ops = run_timeline(sel, T, bodies)
    assert next(o for o in ops if o is not None) == 2


def test_switch_releases_and_the_next_raiser_takes_over() -> None:
    sel = OperatorSelector()
    out = []
    for t in T:
        if abs(t - 4.0) < 0.5 / FPS:
            sel.switch(t)
        # Body 1 raised at 1 s and keeps the hand up; body 2 raises at 4.2 s.
        op = sel.update([person(t, 1, t >= 1.0), person(t, 2, t >= 4.2, x=1.2)], t)
        out.append((t, None if op is None else op.body_id))
    acquired = [(e.t, e.body_id) for e in sel.events if e.kind == "acquired"]
    assert acquired[0][1] == 1
    # After the switch the one whose hand has been up longest since the switch wins: body 1 (its hand never
    # came down), 0.5 s after the switch, not body 2.
    assert acquired[1][1] == 1
    assert acquired[1][0] == pytest.approx(4.0 + 1 / FPS + HOLD, abs=1.0 / FPS + 1e-9)
    assert [o for t, o in out if 4.0 < t < 4.5] == [None] * len([t for t, _ in out if 4.0 < t < 4.5])


def test_switch_to_another_person() -> None:
    sel = OperatorSelector()
    for t in T:
        if abs(t - 4.0) < 0.5 / FPS:
            sel.switch(t)
        sel.update([person(t, 1, 1.0 <= t < 2.0), person(t, 2, t >= 5.0, x=1.2)], t)
    assert [(e.kind, e.body_id, e.reason) for e in sel.events] == [
        ("acquired", 1, "raised_hand"),
        ("released", 1, "switch"),
        ("acquired", 2, "raised_hand"),
    ]
    assert sel.events[2].t == pytest.approx(5.0 + HOLD, abs=1.0 / FPS + 1e-9)


def test_leaving_view_hands_over_after_the_timeout() -> None:
    sel = OperatorSelector()

    def bodies(t):
        out = [person(t, 2, t >= 2.0, x=1.2)]
        if t < 3.0 or t >= 7.0:  # body 1 leaves at 3 s; comes back at 7 s (too late)
            out.append(person(t, 1, 0.5 <= t < 1.5))
        return out

    ops = run_timeline(sel, T, bodies)
    ev = [(e.kind, e.body_id, e.reason) for e in sel.events]
    assert ev == [("acquired", 1, "raised_hand"), ("released", 1, "lost"), ("acquired", 2, "raised_hand")]
    last_seen = T[T < 3.0][-1]
    assert sel.events[1].t == pytest.approx(last_seen + TIMEOUT, abs=1.0 / FPS + 1e-9)
    assert sel.events[2].t == sel.events[1].t  # body 2 had its hand up long enough: it takes over at once
    # While body 1 is away (before the timeout) nobody drives the robot.
    away = [o for t, o in zip(T, ops, strict=True) if 3.0 <= t < last_seen + TIMEOUT - 0.05]
    assert away and all(o is None for o in away)
    assert ops[-1] == 2


def test_a_short_absence_keeps_the_operator() -> None:
    sel = OperatorSelector()

    def bodies(t):
        out = [person(t, 2, True, x=1.2)] if t > 3.0 else []
        if not 2.0 <= t < 3.5:
            out.append(person(t, 1, 0.2 <= t < 1.0))
        return out

    ops = run_timeline(sel, T, bodies)
    assert ops[-1] == 1 and [e.kind for e in sel.events] == ["acquired"]


def test_untracked_bodies_are_out_of_view() -> None:
    sel = OperatorSelector()
    s = person(0.0, 1, True)
    st = s.state.copy()
    st[J.HIP_CENTER] = NOT_TRACKED
    for t in T[:30]:
        assert sel.update([Skeleton(t, s.positions, st, 1)], t) is None


def test_first_policy_takes_the_first_tracked_body() -> None:
    sel = OperatorSelector(OperatorSettings(policy="first"))
    assert sel.update([], 0.0) is None
    op = sel.update([person(0.1, 5, x=1.0), person(0.1, 3)], 0.1)
    assert op is not None and op.body_id == 3
    assert sel.update([person(0.2, 5, x=1.0), person(0.2, 3)], 0.2).body_id == 3  # type: ignore[union-attr]
    with pytest.raises(ValueError, match="policy"):
        OperatorSettings(policy="loudest")


# ------------------------------------------------------------------------------------------------------------
# Real recordings.


@pytest.fixture(scope="module")
def msrc(shared: Path) -> Path:
    return shared / "data" / "msrc12"


@pytest.fixture(scope="module")
def lifter(msrc: Path) -> SkeletonSequence:
    return load(msrc / "P2_1_1A_p12.csv")


@pytest.fixture(scope="module")
def kicker(msrc: Path) -> SkeletonSequence:
    return load(msrc / "P2_2_12A_p09.csv")


@pytest.fixture(scope="module")
def beater(msrc: Path) -> SkeletonSequence:
    return load(msrc / "P3_1_11_p01.csv")


def _raised(seq: SkeletonSequence) -> np.ndarray:
    """(T,) hands above the head by the margin, computed on the raw arrays."""
    p = seq.positions
    hand = np.maximum(p[:, J.HAND_LEFT, 1], p[:, J.HAND_RIGHT, 1])
    return seq.tracked & (hand > p[:, J.HEAD, 1] + MARGIN)


def _first_held(t: np.ndarray, up: np.ndarray, after: float = -np.inf) -> float:
    """The first time in ``t`` at which ``up`` has held continuously for HOLD s, counting from ``after``."""
    start = None
    for ti, u in zip(t, up, strict=True):
        if ti <= after:
            continue
        if not u:
            start = None
            continue
        if start is None:
            start = ti
        if ti - start >= HOLD - 1e-9:
            return float(ti)
    raise AssertionError("never held")


def test_the_recordings_are_what_the_scenes_need(lifter, kicker, beater) -> None:
    tags = {tag for _, tag in lifter.source["marks"]}
    assert any(tag.startswith("G1 ") and "lift outstretched arms" in tag for tag in tags), tags
    assert _raised(lifter).mean() > 0.2  # the arms really go up above the head
    assert not _raised(kicker).any()  # the kicker never raises a hand above the head
    p = kicker.positions[kicker.tracked]
    assert np.max(np.maximum(p[:, J.HAND_LEFT, 1], p[:, J.HAND_RIGHT, 1]) - p[:, J.HEAD, 1]) < -0.2
    assert _raised(beater).mean() > 0.5


def _play(scene, sel: OperatorSelector, switch_at: float | None = None):
    """Feed the scene's frames to ``sel``; ``(times, operator id per frame, bodies in view per frame)``."""
    ops, ids = [], []
    for t in scene.times:
        t = float(t)
        if switch_at is not None and abs(t - switch_at) < 0.5 / FPS:
            sel.switch(t)
        bodies = scene.bodies_at(t)
        op = sel.update(bodies, t)
        ops.append(None if op is None else op.body_id)
        ids.append({b.body_id for b in bodies})
    return np.asarray(scene.times), ops, ids


def test_the_arms_lifter_takes_control_and_keeps_it(lifter, kicker) -> None:
    scene = compose_scene([lifter, kicker], body_ids=[1, 2])  # the kicker 1.2 m to the side
    sel = OperatorSelector()
    times, ops, ids = _play(scene, sel)
    expected = _first_held(lifter.t - lifter.t[0], _raised(lifter))
    assert 2.0 < expected < 6.0
    acquired = [e for e in sel.events if e.kind == "acquired"]
    assert len(acquired) == 1 and acquired[0].body_id == 1
    assert acquired[0].t == pytest.approx(expected, abs=1.0 / FPS + 1e-6)
    # Kept for as long as the lifter is in view, hands up or down; the kicker never drives.
    both = [o for o, i in zip(ops, ids, strict=True) if 1 in i]
    after = [o for t, o, i in zip(times, ops, ids, strict=True) if t >= acquired[0].t and 1 in i]
    assert after and all(o == 1 for o in after)
    assert 2 not in both and 2 not in ops
    assert np.mean(_raised(lifter)) < 0.5  # so "kept" was tested with the hands down most of the time


def test_switch_operator_releases_until_the_next_raise(lifter, kicker) -> None:
    scene = compose_scene([lifter, kicker], body_ids=[1, 2])
    sel = OperatorSelector()
    switch_at = 12.0
    times, ops, _ = _play(scene, sel, switch_at=switch_at)
    t_rel = lifter.t - lifter.t[0]
    # After the switch the lifter's raise counts from the first frame after the switch.
    t_next = float(times[times > switch_at + 0.5 / FPS][0])
    expected = _first_held(t_rel, _raised(lifter), after=t_next - 1.0 / FPS - 1e-6)
    ev = [(e.kind, e.body_id, e.reason) for e in sel.events]
    assert ev == [("acquired", 1, "raised_hand"), ("released", 1, "switch"), ("acquired", 1, "raised_hand")]
    assert sel.events[2].t == pytest.approx(max(expected, t_next + HOLD), abs=1.0 / FPS + 1e-6)
    between = [o for t, o in zip(times, ops, strict=True) if switch_at < t < sel.events[2].t - 1e-6]
    assert between and all(o is None for o in between)


def test_leaving_view_hands_over_to_the_next_raiser(lifter, kicker, beater) -> None:
    cut = int(np.searchsorted(lifter.t - lifter.t[0], 10.0))
    leaves = lifter.slice(0, cut)  # the lifter walks out of view at about 10 s
    scene = compose_scene(
        [leaves, kicker, beater],
        body_ids=[1, 2, 3],
        offsets_m=[(0.0, 0.0, 0.0), (1.2, 0.0, 0.0), (-1.2, 0.0, 0.0)],
    )
    sel = OperatorSelector()
    times, ops, ids = _play(scene, sel)
    last_seen = max(t for t, i in zip(times, ids, strict=True) if 1 in i)
    ev = [(e.kind, e.body_id, e.reason) for e in sel.events]
    assert ev == [("acquired", 1, "raised_hand"), ("released", 1, "lost"), ("acquired", 3, "raised_hand")]
    assert sel.events[1].t == pytest.approx(last_seen + TIMEOUT, abs=1.0 / FPS + 1e-6)
    # The beater has been raising its hands all along (ignored while the lifter led) and takes over.
    t_rel = beater.t - beater.t[0]
    expected = max(sel.events[1].t, _first_held(t_rel, _raised(beater), after=sel.events[1].t - HOLD - 0.1))
    assert sel.events[2].t == pytest.approx(expected, abs=2.0 / FPS)
    assert 2 not in ops


def test_leaving_view_with_nobody_raising_leaves_no_operator(lifter, kicker) -> None:
    cut = int(np.searchsorted(lifter.t - lifter.t[0], 10.0))
    scene = compose_scene([lifter.slice(0, cut), kicker], body_ids=[1, 2])
    sel = OperatorSelector()
    times, ops, _ = _play(scene, sel)
    assert [(e.kind, e.body_id) for e in sel.events] == [("acquired", 1), ("released", 1)]
    assert all(o is None for t, o in zip(times, ops, strict=True) if t > sel.events[1].t)


class _RecordingPipeline:
    def __init__(self) -> None:
        from types import SimpleNamespace

        self.robot = SimpleNamespace(standing_q=np.zeros(2), max_velocity_rad_s=np.full(2, 5.0))
        self.mode = "show"
        self.bodies: list[int] = []
        self._q = np.zeros(2)

    def step(self, s: Skeleton) -> JointCommand:
        self.bodies.append(s.body_id)
        return JointCommand(s.t, self._q)

    def hold(self, t: float) -> JointCommand:
        return JointCommand(t, self._q, held=True)

    def reset(self) -> None:
        pass


def test_the_runtime_imitates_only_the_operator(lifter, kicker) -> None:
    scene = compose_scene([lifter, kicker], body_ids=[1, 2])
    clock = FakeClock()
    frames = [(float(t), scene.bodies_at(float(t))) for t in scene.times if t < 15.0]
    pipe = _RecordingPipeline()
    rt = Runtime(pipe, ScriptedSource(frames, clock), [ListSink(clock)], clock)
    rt.run(duration_s=15.0)
    assert pipe.bodies and set(pipe.bodies) == {1}
    assert rt.operator_id is None or rt.operator_id == 1
    assert rt.stats()["operator_events"][0]["body_id"] == 1


# ------------------------------------------------------------------------------------------------------------
# The auto rule: one person leads after settling, several by the raised hand.

SETTLE = OperatorSettings().settle_s


def auto() -> OperatorSelector:
    return OperatorSelector(OperatorSettings(policy="auto"))


def test_auto_one_person_leads_after_the_settling_time_without_a_gesture() -> None:
    sel = auto()
    ops = run_timeline(sel, T[:90], lambda t: [person(t, 4)])
    first = T[ops.index(4)]
    assert first == pytest.approx(SETTLE, abs=1.0 / FPS + 1e-9)
    assert all(o == 4 for o in ops[ops.index(4) :])
    assert [(e.kind, e.body_id, e.reason) for e in sel.events] == [("acquired", 4, "alone")]


def test_auto_a_detection_gap_does_not_restart_the_settling_but_a_long_absence_does() -> None:
    sel = auto()
    # seen 0-0.5 s, missing for 0.3 s (a detector's gap), seen again: settles at 1 s from the start
    ops = run_timeline(sel, T[:45], lambda t: [] if 0.5 <= t < 0.8 else [person(t, 1)])
    assert T[ops.index(1)] == pytest.approx(SETTLE, abs=1.0 / FPS + 1e-9)
    sel = auto()
    # missing for 0.8 s: the settling time starts again when the person is back
    ops = run_timeline(sel, T[:90], lambda t: [] if 0.5 <= t < 1.3 else [person(t, 1)])
    assert T[ops.index(1)] == pytest.approx(1.3 + SETTLE, abs=1.0 / FPS + 1e-9)


def test_auto_several_people_need_the_raised_hand() -> None:
    sel = auto()
    ops = run_timeline(sel, T[:90], lambda t: [person(t, 1), person(t, 2, x=1.2)])
    assert all(o is None for o in ops)  # nobody leads while two stand there
    ops = run_timeline(sel, T[90:150], lambda t: [person(t, 1), person(t, 2, hand_up=True, x=1.2)])
    assert T[90 + ops.index(2)] == pytest.approx(T[90] + HOLD, abs=1.0 / FPS + 1e-9)
    assert sel.events[-1].reason == "raised_hand"


def test_auto_the_operator_keeps_control_when_someone_else_comes_into_view() -> None:
    sel = auto()
    ops = run_timeline(sel, T, lambda t: [person(t, 1)] + ([person(t, 2, x=1.2)] if t >= 2.0 else []))
    assert all(o == 1 for o in ops[ops.index(1) :])


def test_auto_switch_with_one_person_settles_again() -> None:
    sel = auto()
    run_timeline(sel, T[:60], lambda t: [person(t, 1)])
    assert sel.operator_id == 1
    sel.switch(T[60])
    ops = run_timeline(sel, T[61:120], lambda t: [person(t, 1)])
    assert T[61 + ops.index(1)] == pytest.approx(T[61] + SETTLE, abs=1.0 / FPS + 1e-9)


def test_operator_time_counts_the_seconds_and_the_changes_of_a_take() -> None:
    from kinemimic.runtime import operator_time

    history = [(1.0, 3), (4.0, None), (5.0, 7), (6.0, None), (6.5, 7)]
    took = operator_time(history, 0.0, 10.0)
    assert took.seconds == pytest.approx(3.0 + 1.0 + 3.5)
    assert took.changes == 3 and took.ids == (3, 7, 7)
    took = operator_time(history, 2.0, 5.5)  # a take that starts with an operator in control
    assert took.seconds == pytest.approx(2.0 + 0.5) and took.changes == 1 and took.ids == (3, 7)
    assert operator_time([], 0.0, 10.0).seconds == 0.0 and operator_time([], 0.0, 10.0).changes == 0
    sel = auto()
    run_timeline(sel, T[:60], lambda t: [person(t, 1)])
    assert sel.history == [(pytest.approx(SETTLE, abs=0.04), 1)]


def test_nobody_leading_holds_the_safe_pose_and_the_stats_say_so() -> None:
    clock = FakeClock()
    # two people who never raise a hand, for 4 s
    frames = [(float(t), [person(float(t), 1), person(float(t), 2, x=1.2)]) for t in T[:120]]
    pipe = _RecordingPipeline()
    pipe.robot.standing_q = np.array([0.1, -0.2])
    sink = ListSink(clock)
    rt = Runtime(pipe, ScriptedSource(frames, clock), [sink], clock,
                 settings=RuntimeSettings(operator=OperatorSettings(policy="auto")))  # fmt: skip
    rt.run(duration_s=4.0)
    assert not pipe.bodies
    np.testing.assert_allclose(sink.q, np.broadcast_to([0.1, -0.2], sink.q.shape), atol=1e-12)
    st = rt.stats()["operator"]
    assert st == {"seconds": 0.0, "changes": 0, "ids": []}
