"""Balance (paper §5): the model's properties, and the proof in MuJoCo physics."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from kinemimic.balance import Balancer, BalanceSettings, ComModel, Landing, SingleSupport, Stance
from kinemimic.bench.metrics import fidelity
from kinemimic.motion import CORRECTED
from kinemimic.pipeline import Pipeline, PipelineSettings
from kinemimic.retarget.geometry import dot, normalize
from kinemimic.robot import RobotModel
from kinemimic.sim import simulate_motion
from kinemimic.skeleton import SkeletonSequence
from kinemimic.sources.choreography import MOVES, Body, choreography, skeleton_from_angles

ROBOT = RobotModel.load("mbot")


def _settings(balance: bool = True, **groups: object) -> PipelineSettings:
    """The pipeline's settings with the balance stage on or off and ``groups`` (BalanceSettings fields) replaced."""
    return replace(PipelineSettings(), balance=replace(BalanceSettings(enabled=balance), **groups))


def _brief_trunk(s: PipelineSettings) -> PipelineSettings:
    """``s`` with the trunk averaged as briefly as the arms, as it was before it had a window of its own."""
    return replace(s, filters=replace(s.filters, trunk_window=s.filters.window))


def _sole_normals(q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """COM, both ankle anchors and the left sole's normal, in the robot frame, per frame."""
    li, ri = ROBOT.roles["l_ankle_pitch"], ROBOT.roles["r_ankle_pitch"]
    com, anc = ROBOT.com_and_anchors(q, np.array([li, ri]))
    body = ROBOT.model.site_bodyid[ROBOT.sites["l_sole"]]
    normals = np.array([ROBOT.kinematics(qi).xmat[body].reshape(3, 3)[:, 2].copy() for qi in q])
    return com, anc[:, 0], anc[:, 1], normals


@pytest.mark.parametrize("center", [True, False])
def test_ankles_put_the_com_over_the_segment_between_the_feet(center: bool) -> None:
    """After balancing, the COM lies on the line through the feet along the soles' normal (V is vertical)."""
    seq = choreography([m for m in MOVES if m.name in ("bow", "lean", "squat")])
    res = Pipeline(ROBOT, _settings(True, model=ComModel(center_com=center))).run(seq)
    # where no hip or ankle is at its limit (a 40° bow takes the hips to theirs: the sole cannot turn enough)
    legs = [i for i, nm in enumerate(ROBOT.joint_names) if nm[2:5] in ("hip", "ank")]
    q = res.motion.q
    free = np.all((q[:, legs] > ROBOT.lower_rad[legs] + 0.01) & (q[:, legs] < ROBOT.upper_rad[legs] - 0.01), axis=1)
    pick = (res.balance.support == 0) & free
    assert pick.mean() > 0.5
    com, a_l, a_r, n = _sole_normals(q[pick][::3])
    line = normalize(a_r - a_l)
    rel = com - a_l
    off_line = rel - dot(rel, line)[:, None] * line  # from the line to the COM
    err = np.degrees(np.arccos(np.clip(dot(normalize(off_line), n), -1, 1)))
    assert np.percentile(err, 95) < 2.0
    lam = dot(rel, a_r - a_l) / dot(a_r - a_l, a_r - a_l)
    assert np.all((lam > -0.05) & (lam < 1.05))


def test_a_pose_leaning_past_a_foot_is_corrected_by_shortening_the_far_leg() -> None:
    """Fig. 7: the COM beyond the left foot is classed unstable and corrected: V through (just inside) that foot,
    the far foot lifted back onto the ground plane."""
    T = 30
    # both legs rolled to the left: the feet step out from under the COM, which ends beyond the right foot
    angles = {"l_hip_roll": np.full(T, 0.5), "r_hip_roll": np.full(T, 0.5), "body_roll": np.full(T, -0.5)}
    p = skeleton_from_angles(angles, Body.from_height(1.7), T)
    seq = SkeletonSequence(np.arange(T) / 30, p, np.full((T, 20), 2, np.int8), {"fps": 30})
    res = Pipeline(ROBOT, _settings(True, model=ComModel(center_com=False))).run(seq)
    b = res.balance
    assert np.all(b.stability[-10:] == CORRECTED)
    assert b.shortened_m[-1] > 0.001
    com, a_l, a_r, n = _sole_normals(res.motion.q[-1:])
    # both feet on the plane normal to V, and the COM over the segment
    assert abs(dot(a_r - a_l, n)[0]) < 2e-3
    lam = float(dot(com - a_l, a_r - a_l)[0] / dot(a_r - a_l, a_r - a_l)[0])
    assert -0.05 <= lam <= 1.05


def test_single_leg_support_puts_the_com_over_the_standing_foot() -> None:
    """The model of §5.4 (without the legs' rate limit, under which the soles lag the pose while it binds)."""
    seq = choreography([m for m in MOVES if m.name == "stand on one leg"])
    res = Pipeline(ROBOT, _settings(True, leg_rate_deg_s=1e9)).run(seq)
    b = res.balance
    single = np.nonzero(b.support == 2)[0]
    assert len(single) > 20  # the left foot is lifted: standing on the right
    i = single[len(single) // 2]
    com, a_l, a_r, n = _sole_normals(res.motion.q[i : i + 1])
    v = normalize(com - a_r)
    assert np.degrees(np.arccos(np.clip(dot(v, n)[0], -1, 1))) < 1.5
    assert dot(a_l - a_r, n)[0] > 0.01  # the swing foot is off the ground


def test_imu_inclination_turns_the_soles() -> None:
    seq = choreography([MOVES[0]])
    pipe = Pipeline(ROBOT)
    c0 = pipe.step(seq.frame(10))
    pipe.reset()
    c1 = pipe.step(seq.frame(10), imu_rp=(0.0, 0.1))
    i = ROBOT.roles["l_ankle_pitch"]
    assert abs(abs(c1.q[i] - c0.q[i]) - 0.1) < 0.02


def test_streaming_equals_batch(shared: Path) -> None:
    from kinemimic.sources import load

    seq = load(shared / "data" / "msrc12" / "P3_2_1_p15.csv").only_tracked().slice(0, 300)
    batch = Pipeline(ROBOT).run(seq).motion.q
    p = Pipeline(ROBOT, stream_rate_hz=seq.fps)
    stream = np.array([p.step(f).q for f in seq])
    assert np.abs(stream - batch).max() < 1e-6


@pytest.mark.slow
def test_choreography_stands_with_balance_in_physics() -> None:
    res = Pipeline(ROBOT).run(choreography())
    rep = simulate_motion(res.motion, ROBOT, seed=0)
    assert not rep.fell, rep.summary()


@pytest.mark.slow
def test_the_check_can_fail_balance_off_falls_balance_on_stands(shared: Path) -> None:
    """The same recordings, with and without the balance stage: without it the robot falls on some."""
    from kinemimic.sources import load

    files = [shared / "data" / "msrc12" / f for f in ("P1_2_6A_p08.csv", "P2_1_8_p03.csv", "P2_2_4_p09.csv")]
    off = on = 0
    for f in files:
        seq = load(f)
        for bal in (False, True):
            rep = simulate_motion(Pipeline(ROBOT, _settings(bal)).run(seq).motion, ROBOT, seed=0)
            if bal:
                on += rep.fell
            else:
                off += rep.fell
    assert off >= 2
    assert on < off


def test_balancing_changes_the_pose_little() -> None:
    seq = choreography()
    on = Pipeline(ROBOT).run(seq)
    off = Pipeline(ROBOT, _settings(False)).run(seq)
    f_on = fidelity(ROBOT, on.positions_used, on.motion.q).summary()
    f_off = fidelity(ROBOT, off.positions_used, off.motion.q).summary()
    for seg in ("upper_arm", "forearm", "trunk"):
        assert abs(f_on["per_segment"][seg]["mean"] - f_off["per_segment"][seg]["mean"]) < 0.01
    assert f_on["mean"] - f_off["mean"] < 2.0


def _lift_heights(T: int, start: int, stop: int, lift_m: float = 0.12) -> np.ndarray:
    """The operator's ankle heights (T, 2): the left foot lifted ``lift_m`` over frames [start, stop)."""
    h = np.zeros((T, 2))
    h[start:stop, 0] = lift_m
    return h


def test_no_single_leg_support_from_a_bend_or_a_crouch() -> None:
    """A foot-height difference while both hips are flexed (a squat: Kinect's ankles jump in bends and pick-ups)
    does not start single-leg support; the same difference while standing does."""
    pipe = Pipeline(ROBOT)
    legs = pipe.retargeter.legs
    for name, expect_single in (("squat", False), ("raise hand", True)):
        seq = choreography([m for m in MOVES if m.name == name])
        res = pipe.run(seq)
        q = res.q_unbalanced
        flex = np.minimum(-q[:, legs["l"].idx[2]], -q[:, legs["r"].idx[2]])  # M-bot: flexion is negative pitch
        deep = flex > np.deg2rad(pipe.settings.balance.single.max_flex_deg + 5)
        if expect_single:
            assert not deep.any()
            span = np.arange(len(q) // 4, 3 * len(q) // 4)
        else:
            span = np.nonzero(deep)[0]
            assert len(span) > seq.fps  # over a second deep in the squat
            span = np.arange(span[0], span[-1] + 1)
            assert deep[span].all()
        heights = _lift_heights(len(q), span[0], span[-1] + 1)
        b = Balancer(ROBOT, pipe.retargeter, pipe.settings.balance).run(q, seq.t, heights)
        single = b.support[span] != 0
        assert single.any() == expect_single, name


def test_the_legs_move_no_faster_than_the_rate_limit_and_together() -> None:
    """A jump of the legs (a squat entered at once) is spread over time: no leg joint faster than
    ``leg_rate_deg_s``, all twelve scaled by one factor (the soles keep their relation while it binds)."""
    seq = choreography([m for m in MOVES if m.name == "squat"])
    pipe = Pipeline(ROBOT)
    q = pipe.run(seq).q_unbalanced
    jump = np.concatenate([np.repeat(q[:1], 15, axis=0), np.repeat(q[q.shape[0] // 2][None], 45, axis=0)])
    t = np.arange(len(jump)) / 30.0
    s = pipe.settings.balance
    b = Balancer(ROBOT, pipe.retargeter, s).run(jump, t)
    free = Balancer(ROBOT, pipe.retargeter, replace(s, leg_rate_deg_s=1e9)).run(jump, t)
    legs = np.concatenate([pipe.retargeter.legs[k].idx for k in ("l", "r")])
    speed = np.degrees(np.abs(np.diff(b.q[:, legs], axis=0))) * 30.0
    assert speed.max() <= s.leg_rate_deg_s + 1e-6
    assert speed.max() > 0.9 * s.leg_rate_deg_s  # the jump was faster: the limit bound
    assert np.abs(b.q[-1, legs] - free.q[-1, legs]).max() < 1e-6  # and the pose is reached
    # one factor for all leg joints on the first limited frame
    d_lim = b.q[15, legs] - b.q[14, legs]
    d_free = free.q[15, legs] - b.q[14, legs]
    big = np.abs(d_free) > 1e-3
    ratio = d_lim[big] / d_free[big]
    assert ratio.max() - ratio.min() < 1e-6


@pytest.mark.slow
def test_bend_kick_and_swing_recordings_that_used_to_fall_stand(shared: Path) -> None:
    """MSR Action3D bend (a13), forward kick (a14) and tennis swing (a17) of subjects 1 and 3: with the earlier
    single-leg timing (0.15 s debounce, 0.8 s handover, from any stance), no leg rate limit, free feet and legs
    followed however the operator stands (and the COM centred exactly, as then) the robot fell on each in
    physics; with the defaults it stands."""
    from kinemimic.sources import load

    earlier = {
        "single": SingleSupport(debounce_s=0.15, handover_s=0.8, max_flex_deg=180.0), "leg_rate_deg_s": 1e9,
        "stance": Stance(rate_m_s=None), "trust": None, "model": ComModel(center_band_m=0.0),
    }  # fmt: skip
    for name in ("a13_s01_e01", "a14_s03_e02", "a17_s03_e03"):
        seq = load(shared / "data" / "msr-action3d" / f"{name}_skeleton3D.txt")
        now = simulate_motion(Pipeline(ROBOT).run(seq).motion, ROBOT, seed=0)
        before = simulate_motion(Pipeline(ROBOT, _settings(True, **earlier)).run(seq).motion, ROBOT, seed=0)
        assert before.fell, name
        assert not now.fell, (name, now.summary())


def test_a_step_the_legs_cannot_level_is_scaled_back_and_the_pick_up_stands(shared: Path) -> None:
    """UTKinect pick-ups (subjects 5 and 9): levelling the lunge's feet takes leg-length changes of 36–72 mm and
    the robot falls; with the legs taken toward standing where the feet differ by more than ``max_step_m``
    (10 mm), the change is a fraction of that and it stands. (Both with the feet free to follow the imitation
    and the legs followed however the operator stands, the trunk averaged as briefly as the arms; under the
    defaults it stands too.) The COM is centred exactly in both, as it was before the band."""
    from kinemimic.sources import load, split_segments

    exact = ComModel(center_band_m=0.0)
    for name in ("joints_s05_e01.txt", "joints_s09_e01.txt"):
        pick = next(s for lab, s in split_segments(load(shared / "data" / "utkinect" / name)) if lab == "pickUp")
        loose = _brief_trunk(_settings(True, stance=Stance(max_step_m=None, rate_m_s=None), trust=None, model=exact))
        off = Pipeline(ROBOT, loose).run(pick)
        on = Pipeline(ROBOT, _settings(True, stance=Stance(rate_m_s=None), trust=None, model=exact)).run(pick)
        assert off.balance.shortened_m.max() > 0.03
        assert on.balance.shortened_m.max() < 0.5 * off.balance.shortened_m.max()
        assert simulate_motion(off.motion, ROBOT, seed=0).fell, name
        for res in (on, Pipeline(ROBOT).run(pick)):
            rep = simulate_motion(res.motion, ROBOT, seed=0)
            assert not rep.fell, (name, rep.summary())


def _corner_heights(d, base: str, other: str) -> np.ndarray:  # type: ignore[no-untyped-def]
    """The four corners of sole ``other`` above the plane of sole ``base`` (m), in kinematics ``d``."""
    hl, hw = ROBOT.sole_half_length_m, ROBOT.sole_half_width_m
    corners = np.array([[sx * hl, sy * hw, 0.0] for sx in (-1, 1) for sy in (-1, 1)])
    b, o = ROBOT.sites[base], ROBOT.sites[other]
    c = d.site_xpos[o] + corners @ d.site_xmat[o].reshape(3, 3).T
    return (c - d.site_xpos[b]) @ d.site_xmat[b].reshape(3, 3)[:, 2]


def _soles_misfit(q: np.ndarray) -> np.ndarray:
    """Per frame, how far (m) the right sole's corners lie off the left sole's plane, at most."""
    return np.array([np.abs(_corner_heights(ROBOT.kinematics(qi), "l_sole", "r_sole")).max() for qi in q])


@pytest.mark.slow
def test_feet_stay_level_while_the_weight_comes_back_from_one_leg(shared: Path) -> None:
    """UTKinect s07 walks: after each spell on one leg the weight returns over ``handover_s`` while the support
    leg's drop fades out. The drop used to outlast what the swing foot needed and push it below the support's
    sole (14 mm: the robot stood on one foot with the model's COM between them, and fell). Now both soles lie
    in one plane from when the swing foot is down until the handover ends (leg rate limit off: its joint blend
    is not level)."""
    from kinemimic.sources import load

    seq = load(shared / "data" / "utkinect" / "joints_s07_e01.txt")
    res = Pipeline(ROBOT, _settings(True, leg_rate_deg_s=1e9)).run(seq)
    sup = res.balance.support
    assert (sup != 0).sum() > 20  # it does stand on one leg at times
    double = np.where(sup == 0)[0]
    after = double[np.isin(double - 1, np.where(sup != 0)[0])]  # the first double-support frames after single
    assert len(after) >= 2
    # from when the weight is back below ``release_at`` (the swing foot down) to when the handover is over
    t = res.motion.t
    s = BalanceSettings()
    lo = (1.0 - s.single.release_at) * s.single.handover_s
    window = np.concatenate([np.where((t >= t[i] + lo) & (t <= t[i] + s.single.handover_s))[0] for i in after])
    window = np.unique(window[sup[window] == 0])
    assert len(window) > 10
    assert _soles_misfit(res.motion.q[window]).max() < 1.5e-3


@pytest.mark.slow
def test_planted_feet_shuffle_far_less_than_the_imitation(shared: Path) -> None:
    """UTKinect s07 walks and turns. With the feet free to follow the imitation, in double support the
    ankles' distance across the ground changes at 0.16 m/s (95th percentile) and the feet's relative yaw
    turns thousands of degrees in all; planted feet (the defaults) change their distance at about
    ``stance_rate_m_s`` and turn a small fraction of that. (Not exactly the rates: the leg re-solve and the
    joint limits let some through, and the ground's normal moves with V.)"""
    from kinemimic.sources import load

    seq = load(shared / "data" / "utkinect" / "joints_s07_e01.txt")
    s = BalanceSettings()
    rt = Pipeline(ROBOT).retargeter
    yl, yr = rt.legs["l"].idx[0], rt.legs["r"].idx[0]
    sgn = [np.sign(rt.legs[k].w[0][2]) for k in ("l", "r")]

    def shuffle(res) -> tuple[np.ndarray, float, float]:  # type: ignore[no-untyped-def]
        """Rates (m/s) of the across distance, its path (m) and the relative yaw's path (rad), in double
        support with no handover for the last second."""
        q, t, sup = res.motion.q, res.motion.t, res.balance.support
        _, anc = ROBOT.com_and_anchors(q, np.array([ROBOT.roles["l_ankle_pitch"], ROBOT.roles["r_ankle_pitch"]]))
        d = anc[:, 0] - anc[:, 1]
        v = res.balance.v
        across = np.linalg.norm(d - v * np.sum(d * v, axis=1)[:, None], axis=1)
        psi = sgn[0] * q[:, yl] - sgn[1] * q[:, yr]
        win = int(round(seq.fps))
        settled = np.array([i >= win and not sup[i - win : i + 1].any() for i in range(len(sup))])
        ok = settled[1:] & settled[:-1] & (np.diff(t) > 0)
        step = np.abs(np.diff(across))[ok]
        return step / np.diff(t)[ok], float(step.sum()), float(np.abs(np.diff(psi))[ok].sum())

    free_r, free_path, free_yaw = shuffle(Pipeline(ROBOT, _settings(True, stance=Stance(rate_m_s=None))).run(seq))
    held_r, held_path, held_yaw = shuffle(Pipeline(ROBOT).run(seq))
    assert len(held_r) > 200
    assert np.percentile(free_r, 95) > 5 * s.stance.rate_m_s
    assert np.percentile(held_r, 95) <= 1.25 * s.stance.rate_m_s
    assert held_path < 0.25 * free_path
    assert held_yaw < 0.2 * free_yaw


@pytest.mark.slow
def test_single_support_needs_a_straight_support_leg_and_the_pick_up_stands(shared: Path) -> None:
    """UTKinect s02's pick-up: Kinect's ankles part as the operator bends down. With only the hip checked,
    single support started with the support knee already bent 35° and went on while it bent to 84°: the robot,
    crouched on one leg, fell. Single support now starts only with the support leg's hip and knee within
    ``single_max_flex_deg`` and ends once either passes twice that; the robot stays on both feet and stands."""
    from kinemimic.sources import load, split_segments

    pick = next(s for lab, s in split_segments(load(shared / "data" / "utkinect" / "joints_s02_e01.txt"))
                if lab == "pickUp")  # fmt: skip
    s = BalanceSettings()
    rt = Pipeline(ROBOT).retargeter
    res = Pipeline(ROBOT).run(pick)
    for k, side in ((1, "l"), (2, "r")):
        knee = np.abs(res.q_unbalanced[res.balance.support == k][:, rt.legs[side].idx[3]])
        assert np.all(np.rad2deg(knee) <= 2 * s.single.max_flex_deg + 1e-9)
    rep = simulate_motion(res.motion, ROBOT, seed=0)
    assert not rep.fell, rep.summary()
    # with the support-leg checks off, single support lasts through the crouch
    loose = Pipeline(ROBOT, _settings(True, single=SingleSupport(max_flex_deg=180.0))).run(pick)
    knees = np.abs(loose.q_unbalanced[:, [rt.legs["l"].idx[3], rt.legs["r"].idx[3]]])
    on_one = loose.balance.support
    crouch = np.where(on_one == 1, knees[:, 0], np.where(on_one == 2, knees[:, 1], 0.0))
    assert np.rad2deg(crouch).max() > 60.0


@pytest.mark.slow
def test_feet_never_closer_than_the_soles_allow_and_the_narrow_stance_stands(shared: Path) -> None:
    """MSR Action3D a18 s03 e02 starts with both hips rolled in: the imitated feet stand 15 mm apart side by
    side, the soles overlapping, and the robot fell sideways off a support narrower than a foot. The soles now
    never come closer side by side than their widths and ``feet_gap_m`` (the left ankle from the right along
    the feet's lateral axis, measured here across V), and it stands."""
    from kinemimic.sources import load

    seq = load(shared / "data" / "msr-action3d" / "a18_s03_e02_skeleton3D.txt")
    s = BalanceSettings()
    narrow = Pipeline(ROBOT, _settings(True, stance=Stance(feet_gap_m=-1.0))).run(seq)  # no floor under the distance
    res = Pipeline(ROBOT).run(seq)
    lo = 2 * ROBOT.sole_half_width_m + s.stance.feet_gap_m

    def across(r) -> np.ndarray:  # type: ignore[no-untyped-def]
        ankles = np.array([ROBOT.roles["l_ankle_pitch"], ROBOT.roles["r_ankle_pitch"]])
        _, anc = ROBOT.com_and_anchors(r.motion.q, ankles)
        d = anc[:, 0] - anc[:, 1]
        v = r.balance.v
        return np.linalg.norm(d - v * np.sum(d * v, axis=1)[:, None], axis=1)

    assert across(narrow).min() < 0.5 * lo
    assert across(res)[res.balance.support == 0].min() > lo - 2e-3
    assert simulate_motion(narrow.motion, ROBOT, seed=0).fell
    rep = simulate_motion(res.motion, ROBOT, seed=0)
    assert not rep.fell, rep.summary()


def _turned_from_sensor_deg(seq: SkeletonSequence) -> np.ndarray:
    """Per frame, how far (deg) the operator's shoulders and hips are turned from facing the sensor."""
    from kinemimic.skeleton import Joint

    P = seq.positions
    v = (P[:, Joint.SHOULDER_LEFT] - P[:, Joint.SHOULDER_RIGHT]) + (P[:, Joint.HIP_LEFT] - P[:, Joint.HIP_RIGHT])
    return np.degrees(np.arctan2(np.abs(v[:, 2]), np.abs(v[:, 0])))


def test_the_legs_stop_following_an_operator_turned_from_the_sensor(shared: Path) -> None:
    """UTKinect s08 walks across the view turned sideways: the sensor's legs then jump about (36° per frame
    over the eight hip and knee joints). Where the operator has been turned more than 60° for a third of a
    second, the robot's legs hardly move, no single-leg support starts, and with the trust gate off they jump
    with the sensor's."""
    from kinemimic.sources import load

    seq = load(shared / "data" / "utkinect" / "joints_s08_e02.txt")
    face = _turned_from_sensor_deg(seq)
    side = np.array([face[max(0, i - 10) : i + 1].min() > 60.0 for i in range(len(face))])
    idx = np.where(side[1:] & side[:-1])[0]
    assert len(idx) > 20
    legs = [ROBOT.joint_names.index(s + n) for s in ("l_", "r_") for n in ("hip_yaw", "hip_roll", "hip_pitch", "knee")]
    on = Pipeline(ROBOT).run(seq)
    off = Pipeline(ROBOT, _settings(True, trust=None)).run(seq)
    moved_on = np.abs(np.diff(on.motion.q[:, legs], axis=0))[idx].sum(1).mean()
    moved_off = np.abs(np.diff(off.motion.q[:, legs], axis=0))[idx].sum(1).mean()
    assert moved_off > np.deg2rad(15.0)
    assert moved_on < 0.2 * moved_off
    assert (on.balance.support[idx + 1] == 0).all()


@pytest.mark.slow
def test_recordings_that_fell_on_legs_the_sensor_lost_stand(shared: Path) -> None:
    """UTKinect s01 walks in turned toward profile and stands on one leg on legs the sensor reports jumping
    about, and an MSRC-12 kick turns the hips past 50°: both fell in physics with the legs followed however the
    operator stands (and the trunk averaged as briefly as the arms); with the trust gate they stand."""
    from kinemimic.sources import load

    for path in (shared / "data" / "utkinect" / "joints_s01_e02.txt", shared / "data" / "msrc12" / "P2_2_12A_p09.csv"):
        seq = load(path)
        loose = _brief_trunk(_settings(True, trust=None))
        before = simulate_motion(Pipeline(ROBOT, loose).run(seq).motion, ROBOT, seed=0)
        now = simulate_motion(Pipeline(ROBOT).run(seq).motion, ROBOT, seed=0)
        assert before.fell, path.name
        assert not now.fell, (path.name, now.summary())


@pytest.mark.slow
def test_on_one_foot_the_body_turns_over_it_slowly_and_the_carry_stands(shared: Path) -> None:
    """UTKinect s05 lifts a knee while turning: the imitated support hip yaws by some 40° in half a second, the
    body spinning over the one foot, and the robot fell. On one foot the support hip's yaw now changes at most
    ``support_yaw_rate_deg_s`` (20°/s), and it stands."""
    from kinemimic.sources import load

    seq = load(shared / "data" / "utkinect" / "joints_s05_e01.txt")
    rate = np.deg2rad(BalanceSettings().stance.support_yaw_rate_deg_s)
    free = Pipeline(ROBOT, _settings(True, stance=Stance(support_yaw_rate_deg_s=None))).run(seq)
    held = Pipeline(ROBOT).run(seq)

    def yaw_speeds(res) -> np.ndarray:  # type: ignore[no-untyped-def]
        """The support hip yaw's speed (rad/s) on frames well into single support (the swing foot released)."""
        t, sup = res.motion.t, res.balance.support
        out = []
        for i in range(1, len(t)):
            start = np.searchsorted(t, t[i] - BalanceSettings().single.handover_s)
            if sup[i] != 0 and (sup[start : i + 1] == sup[i]).all():
                j = ROBOT.joint_names.index(("l_" if sup[i] == 1 else "r_") + "hip_yaw")
                out.append(abs(res.motion.q[i, j] - res.motion.q[i - 1, j]) / (t[i] - t[i - 1]))
        return np.array(out)

    v_free, v_held = yaw_speeds(free), yaw_speeds(held)
    assert len(v_held) > 20
    assert v_free.max() > 2.0 * rate
    assert v_held.max() <= rate * 1.001
    assert simulate_motion(free.motion, ROBOT, seed=0).fell
    rep = simulate_motion(held.motion, ROBOT, seed=0)
    assert not rep.fell, rep.summary()


@pytest.mark.slow
def test_a_high_swing_foot_comes_down_before_the_weight_returns_and_the_pick_up_stands(shared: Path) -> None:
    """UTKinect s03 e02 stands on one leg with the other raised far behind, then bends to pick something up.
    Without the landing the weight goes back to both feet with the raised foot still some 130 mm up, the
    support leg crouches deep to reach it down, and the robot falls. With it the foot comes down first (both
    legs to the standing pose, still on one foot): wherever single support ends, the swing foot is within about
    ``land_lift_m`` of the ground, and the robot stands."""
    from kinemimic.sources import load

    seq = load(shared / "data" / "utkinect" / "joints_s03_e02.txt")
    lift_max = Landing().lift_m
    assert lift_max is not None

    def lifts_at_handback(res) -> np.ndarray:  # type: ignore[no-untyped-def]
        """The swing ankle's height above the support ankle, along support ankle → COM, where single support ends."""
        sup = res.balance.support
        ends = np.where((sup[:-1] != 0) & (sup[1:] == 0))[0]
        li, ri = ROBOT.roles["l_ankle_pitch"], ROBOT.roles["r_ankle_pitch"]
        com, anc = ROBOT.com_and_anchors(res.motion.q[ends], np.array([li, ri]))
        support_left = sup[ends] == 1
        foot = np.where(support_left[:, None], anc[:, 0], anc[:, 1])
        swing = np.where(support_left[:, None], anc[:, 1], anc[:, 0])
        return dot(swing - foot, normalize(com - foot))

    before = Pipeline(ROBOT, _settings(True, landing=None)).run(seq)
    now = Pipeline(ROBOT).run(seq)
    assert lifts_at_handback(before).max() > 2.0 * lift_max
    assert len(lifts_at_handback(now)) > 0
    # (measured here on the commanded pose, after the legs' rate limit; the stage measures it before)
    assert lifts_at_handback(now).max() < 1.2 * lift_max
    assert simulate_motion(before.motion, ROBOT, seed=0).fell
    rep = simulate_motion(now.motion, ROBOT, seed=0)
    assert not rep.fell, rep.summary()


def test_a_trunk_swung_side_to_side_is_averaged_over_a_second_and_the_robot_stands(shared: Path) -> None:
    """UTKinect s02 e01 at the live loop's 50 Hz: in its first seconds the sensor's trunk swings from one side
    to the other, and with the trunk averaged over the arms' 0.2 s window the robot's trunk roll turns about 58°
    in a quarter second: the upper body's swing rocks the robot off its feet and it falls on every backlash
    draw. With the trunk averaged over a second (``trunk_window``, the default) that swing is well under
    40° and the robot stands on every draw."""
    from kinemimic.sources import load

    seq = load(shared / "data" / "utkinect" / "joints_s02_e01.txt")
    seq = seq.slice(0, int(np.searchsorted(seq.t, seq.t[0] + 6.0))).resampled(50.0)
    j = ROBOT.roles["trunk_roll"]

    def run(window: int) -> tuple[float, list[bool]]:
        s = PipelineSettings()
        m = Pipeline(ROBOT, replace(s, filters=replace(s.filters, trunk_window=window))).run(seq).motion
        q = np.degrees(m.q[:, j])
        swing = float(np.abs(q[12:] - q[:-12]).max())  # 12 ticks: 0.24 s
        return swing, [simulate_motion(m, ROBOT, seed=sd).fell for sd in (0, 1, 2)]

    short_swing, short_fell = run(_brief_trunk(PipelineSettings()).filters.trunk_window)
    swing, fell = run(PipelineSettings().filters.trunk_window)
    assert short_swing > 50.0 and all(short_fell), (short_swing, short_fell)
    assert swing < 40.0 and not any(fell), (swing, fell)


def _swing_clearance(res) -> np.ndarray:  # type: ignore[no-untyped-def]
    """Per 50 Hz single-support frame held 0.2 s past the handover (the weight moved, the legs caught up with
    their rate limit): the swing sole's lowest corner above the support sole's plane (m)."""
    sup = res.balance.support
    held = int(round((BalanceSettings().single.handover_s + 0.2) * 50))
    out = []
    for i in range(held, len(sup)):
        if sup[i] == 0 or not (sup[i - held : i + 1] == sup[i]).all():
            continue
        s, w = ("r_sole", "l_sole") if sup[i] == 2 else ("l_sole", "r_sole")
        out.append(_corner_heights(ROBOT.kinematics(res.motion.q[i]), s, w).min())
    return np.array(out)


@pytest.mark.slow
def test_a_released_swing_foot_clears_the_floor_and_the_knee_lift_stands(shared: Path) -> None:
    """UTKinect s05 e02 at the live loop's 50 Hz lifts a knee while turning. Released to its imitated lift,
    the robot's swing foot hung a few millimetres over the floor while its hip yawed 20° and its ankle pitched
    25° in a fifth of a second; it scraped the floor and the robot fell on every backlash draw. Raised to at
    least ``swing_clearance_m`` (20 mm) off the support sole's plane once released, it clears the floor and
    the robot stands on every draw."""
    from kinemimic.sources import load

    seq = load(shared / "data" / "utkinect" / "joints_s05_e02.txt").resampled(50.0)
    clear = BalanceSettings().single.swing_clearance_m
    low = Pipeline(ROBOT, _settings(True, single=SingleSupport(swing_clearance_m=0.0))).run(seq)
    now = Pipeline(ROBOT).run(seq)
    assert _swing_clearance(low).min() < 0.75 * clear
    # 17 mm at the least: the support leg straightens slowly after release, and while the swing hip yaws 40°
    # the swing leg's shortening lags a few frames behind under the legs' one rate limit
    assert _swing_clearance(now).min() > 0.8 * clear
    assert all(simulate_motion(low.motion, ROBOT, seed=sd).fell for sd in (0, 1, 2))
    for sd in (0, 1, 2):
        rep = simulate_motion(now.motion, ROBOT, seed=sd)
        assert not rep.fell, (sd, rep.summary())


#: the robot's own crouch not checked before single support, and only the swing foot's height making it land
_UNBOUNDED = {"single": SingleSupport(max_crouch_deg=180.0), "landing": Landing(reach_m=None)}


def _support_knee_at_starts(res, legs) -> np.ndarray:  # type: ignore[no-untyped-def]
    """The robot's support knee (deg, its command the frame before) at each start of single support."""
    sup, q = res.balance.support, res.motion.q
    starts = np.nonzero((sup[1:] != 0) & (sup[:-1] == 0))[0] + 1
    return np.array([np.degrees(abs(q[i - 1, legs["l" if sup[i] == 1 else "r"].idx[3]])) for i in starts])


@pytest.mark.slow
def test_no_single_support_from_a_robot_already_crouched_on_that_leg(shared: Path) -> None:
    """UTKinect s02 e02: in double support the legs' levelling bends the robot's right knee to 43° while the
    operator's stays straight; a handover from there let the robot go on a knee bent 64-71°, and it fell
    over its support foot's outer edge. Single support now waits for the robot's own support knee to be
    within ``single_max_crouch_deg``."""
    from kinemimic.sources import load

    seq = load(shared / "data" / "utkinect" / "joints_s02_e02.txt")
    limit = BalanceSettings().single.max_crouch_deg
    before = Pipeline(ROBOT, _settings(True, **_UNBOUNDED))
    now = Pipeline(ROBOT)
    assert _support_knee_at_starts(before.run(seq), before.retargeter.legs).max() > limit
    knees = _support_knee_at_starts(now.run(seq), now.retargeter.legs)
    assert len(knees) >= 3 and knees.max() <= limit


@pytest.mark.slow
def test_a_straight_leg_swung_forward_is_handed_over_without_a_fall(shared: Path) -> None:
    """UTKinect s10 e01 at the live loop's 50 Hz swings a straight leg forward and out, from one foot to the
    other. The handover crouched the support knee to 60°; released, the support leg straightened within a
    fifth of a second and the robot fell backward (backlash draw 1), and as the weight came back the straight
    swing leg could be brought down only by crouching the support leg again. With the support leg's crouch
    bounded and slowed after release, and a swing leg that cannot reach the floor landing first, it stands."""
    from kinemimic.sources import load

    seq = load(shared / "data" / "utkinect" / "joints_s10_e01.txt").resampled(50.0)
    now = Pipeline(ROBOT).run(seq)
    assert (now.balance.support != 0).mean() > 0.05  # it still stands on one leg (a tenth of the time)
    rep = simulate_motion(now.motion, ROBOT, seed=1)
    assert not rep.fell, rep.summary()


def test_a_com_within_the_band_leaves_the_legs_as_imitated_and_the_robot_stands(shared: Path) -> None:
    """MSRC-12 P2_1_1A: the operator stands with the weight a little to one side. Centred exactly
    (``center_band_m`` 0) the leg lengths tilt the body to put the COM over the feet's middle, a few mm of
    length that a near-straight leg pays for with a 20–30° knee bend; within the band the legs keep the
    imitated shape, the COM stays within the band of the middle and the robot stands in physics."""
    from kinemimic.sources import load

    seq = load(shared / "data" / "msrc12" / "P2_1_1A_p12.csv").only_tracked()
    legs = [f"{s}_{seg}" for s in "lr" for seg in ("thigh", "shank")]
    runs = {}
    band_m = ComModel().center_band_m
    assert band_m > 0
    for band in (0.0, band_m):
        res = Pipeline(ROBOT, _settings(True, model=ComModel(center_band_m=band))).run(seq)
        err = fidelity(ROBOT, res.positions_used, res.motion.q).errors_deg
        runs[band] = (res, float(np.mean([err[k].mean() for k in legs])))
    (tight, e_tight), (wide, e_wide) = runs[0.0], runs[band_m]
    assert e_tight - e_wide > 2.0  # the centring's cost in the legs, gone
    assert np.mean(wide.balance.shortened_m > 0.001) < 0.5 * np.mean(tight.balance.shortened_m > 0.001)
    # the COM over the feet's segment, within the band of its middle (double support, no correction)
    q = wide.motion.q
    pick = (wide.balance.support == 0) & (wide.balance.stability != CORRECTED)
    assert pick.mean() > 0.9
    li, ri = ROBOT.roles["l_ankle_pitch"], ROBOT.roles["r_ankle_pitch"]
    com, anc = ROBOT.com_and_anchors(q[pick][::5], np.array([li, ri]))
    line = anc[:, 1] - anc[:, 0]
    lam = dot(com - anc[:, 0], line) / dot(line, line)
    off_m = (lam - 0.5) * np.linalg.norm(line, axis=1)
    assert np.percentile(np.abs(off_m), 95) < band_m + 0.003
    assert np.all((lam > 0.2) & (lam < 0.8))
    assert not simulate_motion(wide.motion, ROBOT, seed=0).fell
