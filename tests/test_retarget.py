"""Closed-form retargeting: angles recovered from skeletons made with known angles, mirror properties."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kinemimic.retarget import Retargeter, mirror_positions
from kinemimic.robot import RobotModel
from kinemimic.sources.choreography import Body, choreography, skeleton_from_angles

ROBOT = RobotModel.load("mbot")
RT = Retargeter(ROBOT)

# Angles (rad) the round trip draws, inside the robot's limits. The arms stay out of the shoulder's
# singular cone (upper arm within ~30° of the pitch axis, where the pitch is not determined by the upper arm)
# and in the branch nearest the standing pose; the knee stays bent enough for its plane to be defined.
RANGES = {
    "l_shoulder_pitch": (-1.5, 1.4),
    "l_shoulder_roll": (-0.3, 1.0),
    "l_elbow": (-2.5, 2.5),
    "r_shoulder_pitch": (-1.5, 1.4),
    "r_shoulder_roll": (-1.0, 0.3),
    "r_elbow": (-2.5, 2.5),
    "trunk_roll": (-0.5, 0.5),
    "l_hip_yaw": (-0.75, 0.75),
    "l_hip_roll": (-0.5, 1.0),
    "l_hip_pitch": (-1.9, 0.5),
    "l_knee": (0.45, 2.2),
    "r_hip_yaw": (-0.75, 0.75),
    "r_hip_roll": (-1.0, 0.5),
    "r_hip_pitch": (-1.9, 0.5),
    "r_knee": (0.45, 2.2),
}


def _angdiff(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.abs(np.angle(np.exp(1j * (a - b))))


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), height=st.floats(1.5, 1.95), vary=st.floats(0.0, 0.2))
def test_round_trip_recovers_angles_within_2_degrees(seed: int, height: float, vary: float) -> None:
    rng = np.random.default_rng(seed)
    T = 64
    angles = {k: rng.uniform(lo, hi, T) for k, (lo, hi) in RANGES.items()}
    # keep the upper arm out of the singular cone around the pitch axis: |roll| <= 60 deg
    body_pose = {
        "body_yaw": rng.uniform(-0.6, 0.6, T),
        "body_pitch": rng.uniform(-0.3, 0.6, T),
        "body_roll": rng.uniform(-0.25, 0.25, T),
    }
    body = Body.from_height(height, rng, vary)
    p = skeleton_from_angles({**angles, **body_pose}, body, T, position_cam=(rng.uniform(-1, 1), 0.0, 2.5))
    res = RT.solve(p)
    for name, truth in angles.items():
        got = res.q[:, ROBOT.roles[name]]
        err = np.rad2deg(_angdiff(got, truth))
        assert err.max() < 2.0, f"{name}: max error {err.max():.2f} deg"


def test_straight_legs_have_no_yaw_and_flat_feet() -> None:
    body = Body.from_height(1.75)
    p = skeleton_from_angles({}, body, 1)
    q = RT.solve(p).q[0]
    for s in ("l", "r"):
        for j in ("hip_yaw", "hip_roll", "hip_pitch", "knee", "ankle_pitch", "ankle_roll"):
            assert abs(q[ROBOT.roles[f"{s}_{j}"]]) < 1e-3  # rad


def test_ankles_put_soles_parallel_to_the_requested_up() -> None:
    rng = np.random.default_rng(3)
    T = 50
    q = np.tile(ROBOT.standing_q, (T, 1))
    legs = RT.legs["l"]
    q[:, legs.idx[0]] = rng.uniform(-0.5, 0.5, T)
    q[:, legs.idx[1]] = rng.uniform(-0.3, 0.6, T)
    q[:, legs.idx[2]] = rng.uniform(-1.0, 0.3, T)
    q[:, legs.idx[3]] = rng.uniform(0.0, 1.5, T)
    up = np.column_stack([rng.uniform(-0.3, 0.3, T), rng.uniform(-0.3, 0.3, T), np.ones(T)])
    up /= np.linalg.norm(up, axis=1, keepdims=True)
    q[:, legs.idx[4:6]] = RT.ankles_for_up("l", q[:, legs.idx[:4]], up)
    foot = ROBOT.model.site_bodyid[ROBOT.sites["l_sole"]]
    for i in range(T):
        d = ROBOT.kinematics(q[i])
        sole_normal = d.xmat[foot].reshape(3, 3)[:, 2]
        assert np.degrees(np.arccos(np.clip(sole_normal @ up[i], -1, 1))) < 0.5


def test_mirror_twice_is_identity_on_real_frames(shared) -> None:
    from kinemimic.sources import load

    seq = load(shared / "data" / "msrc12" / "P1_2_3_p08.csv").only_tracked()
    q = RT.solve(seq.positions[::5]).q
    assert np.allclose(ROBOT.mirror(ROBOT.mirror(q)), q)


def test_face_to_face_is_the_mirror_of_show_on_real_frames(shared) -> None:
    """Retargeting the mirror image equals mirroring the robot's angles: the profile's mirror map agrees
    with the kinematics (neck excluded: in face-to-face mode the robot looks at the operator)."""
    from kinemimic.sources import load

    seq = load(shared / "data" / "msrc12" / "P3_1_9_p10.csv").only_tracked()
    p = np.asarray(seq.positions[::3])
    q_show = RT.solve(p, mode="show").q
    q_mirror = Retargeter(ROBOT).solve(mirror_positions(p), mode="show").q
    body = [i for i, n in enumerate(ROBOT.joint_names) if not n.startswith("neck")]
    diff = np.rad2deg(_angdiff(ROBOT.mirror(q_show)[:, body], q_mirror[:, body]))
    assert np.percentile(diff, 99) < 0.5


def test_gaze_points_the_eyes_at_the_operator_head() -> None:
    body = Body.from_height(1.8)
    rng = np.random.default_rng(1)
    T = 20
    p = skeleton_from_angles({}, body, T, position_cam=(0.0, 0.0, 2.5))
    p = p + np.column_stack([rng.uniform(-0.6, 0.6, T), np.zeros(T), rng.uniform(-0.4, 0.6, T)])[:, None, :]
    q = RT.solve(p, mode="mirror").q
    eyes_cam = np.asarray(RT.settings.robot_eyes_cam_m)
    from kinemimic.retarget.solver import R_CAM_ROBOT_FACING

    head_robot = (p[:, 3] - eyes_cam) @ R_CAM_ROBOT_FACING
    for i in range(T):
        d = ROBOT.kinematics(q[i])
        gaze = d.site_xmat[ROBOT.sites["eyes"]].reshape(3, 3)[:, 0]
        want = head_robot[i] / np.linalg.norm(head_robot[i])
        assert np.degrees(np.arccos(np.clip(gaze @ want, -1, 1))) < 3.0


def test_choreography_is_faithful_in_both_modes() -> None:
    from kinemimic.bench.metrics import fidelity

    seq = choreography()
    for mode in ("show", "mirror"):
        q = RT.solve(seq.positions, mode=mode).q
        f = fidelity(ROBOT, np.asarray(seq.positions), ROBOT.clip(q), mode).summary()
        for seg in ("upper_arm", "thigh", "shank", "trunk"):
            assert f["per_segment"][seg]["mean"] < 3.0, (mode, seg, f)


@pytest.mark.parametrize("side", ["l", "r"])
def test_arm_switches_branch_with_hysteresis_at_a_limit(side: str) -> None:
    """An arm swept overhead: whichever branch it starts in, it never runs past a limit by more than the
    hysteresis, and it does not chatter between branches."""
    T = 200
    sgn = 1.0 if side == "l" else -1.0
    roll = sgn * np.linspace(0.2, 2.9, T)
    p = skeleton_from_angles({f"{side}_shoulder_roll": roll, f"{side}_elbow": -0.6}, Body.from_height(1.7), T)
    from kinemimic.retarget import RetargetState

    st_ = RetargetState()
    res = RT.solve(p, st_)
    k = 0 if side == "l" else 1
    switches = int(np.sum(np.diff(res.branch[:, k]) != 0))
    assert switches <= 1
    arm = RT.arms[side].idx
    assert res.limit_excess[:, arm].max() < np.deg2rad(RT.settings.branch_hysteresis_deg) + 1e-6
