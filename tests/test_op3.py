"""ROBOTIS OP3 from its profile alone (robots/op3/profile.toml) on the shared mesh-free MJCF: the profile
agrees with the model's geometry, every real recording retargets in both modes, and the robot stands and
imitates in physics. No code path here or in the package knows it is an OP3."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from kinemimic.bench import load_robot
from kinemimic.bench.metrics import fidelity
from kinemimic.pipeline import Pipeline
from kinemimic.retarget import Retargeter, mirror_positions
from kinemimic.robot import RobotModel
from kinemimic.servo.servomap import ServoMap
from kinemimic.sim import Simulation
from kinemimic.sources import load

ROBOTIS_IDS = (
    "r_sho_pitch",
    "l_sho_pitch",
    "r_sho_roll",
    "l_sho_roll",
    "r_el",
    "l_el",
    "r_hip_yaw",
    "l_hip_yaw",
    "r_hip_roll",
    "l_hip_roll",
    "r_hip_pitch",
    "l_hip_pitch",
    "r_knee",
    "l_knee",
    "r_ank_pitch",
    "l_ank_pitch",
    "r_ank_roll",
    "l_ank_roll",
    "head_pan",
    "head_tilt",
)


@pytest.fixture(scope="module")
def op3(shared: Path) -> RobotModel:
    return load_robot("op3", mjcf=shared / "models" / "robotis_op3" / "scene.xml")


def _angdiff(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.abs(np.angle(np.exp(1j * (a - b))))


def _msrc12(shared: Path) -> list[Path]:
    files = sorted((shared / "data" / "msrc12").glob("*.csv"))
    assert len(files) == 24
    return files


def test_loads_from_the_profile_with_roles_limits_and_sites(op3: RobotModel) -> None:
    assert op3.name == "op3" and op3.n == 20
    assert op3.joint_names == ROBOTIS_IDS
    assert op3.role("trunk_roll") is None and op3.role("l_toe") is None
    assert op3.joint_names[op3.roles["l_shoulder_pitch"]] == "l_sho_pitch"
    assert op3.joint_names[op3.roles["neck_tilt"]] == "head_tilt"
    assert abs(op3.total_mass_kg - 3.15) < 0.01
    m = op3.model
    assert np.allclose(m.jnt_range[op3.joint_ids], np.stack([op3.lower_rad, op3.upper_rad], 1))
    lim = np.deg2rad(108.0)
    knees = {op3.roles["l_knee"], op3.roles["r_knee"]}
    yaws = {op3.roles["l_hip_yaw"], op3.roles["r_hip_yaw"]}  # the human hip's rotation range
    for i in range(op3.n):
        if i in knees:
            assert op3.upper_rad[i] - op3.lower_rad[i] == pytest.approx(lim)
        elif i in yaws:
            assert op3.lower_rad[i] == pytest.approx(-np.deg2rad(45)) and op3.upper_rad[i] == pytest.approx(
                np.deg2rad(45)
            )
        else:
            assert op3.lower_rad[i] == pytest.approx(-lim) and op3.upper_rad[i] == pytest.approx(lim)
    # the hand is ROBOTIS's arm end, 0.15 m out along the forearm from the elbow
    rest = op3.rest
    for s in ("l", "r"):
        fore = rest.site[f"{s}_hand"] - rest.anchor[op3.roles[f"{s}_elbow"]]
        assert np.linalg.norm(fore) == pytest.approx(0.15)
        assert np.sign(fore[1]) == (1 if s == "l" else -1)


def test_each_knee_range_is_on_the_side_it_flexes(op3: RobotModel) -> None:
    """Each knee's range runs from straight to fully bent, and bending puts the ankle behind the knee (the
    left knee flexes positive, the right one, whose axis is negated, negative)."""
    for s in ("l", "r"):
        k = op3.roles[f"{s}_knee"]
        assert min(abs(op3.lower_rad[k]), abs(op3.upper_rad[k])) == 0.0
        for frac in (0.25, 0.5, 1.0):
            q = op3.standing_q.copy()
            far = op3.lower_rad[k] if abs(op3.lower_rad[k]) > abs(op3.upper_rad[k]) else op3.upper_rad[k]
            q[k] = frac * far  # the range runs from straight (0) to this end
            d = op3.kinematics(q)
            knee = d.xanchor[op3.joint_ids[k]]
            ankle = d.xanchor[op3.joint_ids[op3.roles[f"{s}_ankle_pitch"]]]
            assert ankle[0] < knee[0] - 0.01, (s, frac)


def test_mirror_map_reflects_the_geometry(op3: RobotModel) -> None:
    """For random poses the robot at mirror(q) is the reflection (y -> -y, sides swapped) of it at q."""
    rng = np.random.default_rng(5)
    keys = [("l_hand", "r_hand"), ("l_sole", "r_sole"), ("head_top", "head_top"), ("eyes", "eyes")]
    for _ in range(20):
        q = rng.uniform(op3.lower_rad, op3.upper_rad)
        a = op3.kinematics(q)
        pa = {k: a.site_xpos[op3.sites[k]].copy() for pair in keys for k in pair}
        b = op3.kinematics(op3.mirror(q))
        for left, right in keys:
            assert np.allclose(b.site_xpos[op3.sites[right]], pa[left] * [1, -1, 1], atol=1e-9)
    q = rng.normal(size=(5, op3.n))
    assert np.allclose(op3.mirror(op3.mirror(q)), q)


def test_face_to_face_is_the_mirror_of_show_on_real_frames(op3: RobotModel, shared: Path) -> None:
    """Retargeting the mirror image of a real skeleton equals robot.mirror(q) of the original (neck excluded:
    face to face the robot looks at the operator)."""
    body = [i for i, n in enumerate(op3.joint_names) if not n.startswith("head")]
    for name in ("P3_1_9_p10.csv", "P1_2_3_p08.csv"):
        p = np.asarray(load(shared / "data" / "msrc12" / name).only_tracked().positions[::3])
        q_show = Retargeter(op3).solve(p, mode="show").q
        q_mirror = Retargeter(op3).solve(mirror_positions(p), mode="show").q
        diff = np.rad2deg(_angdiff(op3.mirror(q_show)[:, body], q_mirror[:, body]))
        assert np.percentile(diff, 99) < 0.5, name


def test_servo_map_is_dynamixel_ticks_in_robotis_ids(op3: RobotModel) -> None:
    sm = ServoMap.from_profile(op3.profile["joints"])
    assert sm.ids.tolist() == list(range(1, 21))
    assert tuple(sm.joint_names.tolist()) == op3.joint_names
    assert np.all(sm.to_ticks(np.zeros(20)) == 2048)
    q = np.full(20, np.pi / 2)
    assert np.all(np.abs(sm.to_ticks(q) - 3072) <= 1)
    assert np.allclose(sm.from_ticks(sm.to_ticks(op3.standing_q)), op3.standing_q, atol=sm.tick_resolution_rad())


@pytest.mark.slow
def test_retargets_every_msrc12_recording_in_both_modes(op3: RobotModel, shared: Path) -> None:
    """The whole pipeline on all 24 recordings, show and face to face: finite, within the limits; the
    fidelity is printed and the upper arms and legs (which the robot can follow) are close."""
    seqs = [load(f) for f in _msrc12(shared)]
    for mode in ("show", "mirror"):
        pipe = Pipeline(op3)
        pipe.mode = mode
        P, Q = [], []
        for seq in seqs:
            res = pipe.run(seq)
            q = res.motion.q
            assert np.all(np.isfinite(q)), seq.source["path"]
            assert np.all(q >= op3.lower_rad - 1e-9) and np.all(q <= op3.upper_rad + 1e-9)
            rq = Retargeter(op3).solve(res.positions_used[res.tracked], mode=mode).q
            P.append(res.positions_used[res.tracked])
            Q.append(op3.clip(rq))
        f = fidelity(op3, np.concatenate(P), np.concatenate(Q), mode).summary()
        print(f"op3 {mode}: fidelity {f}")
        assert f["per_segment"]["upper_arm"]["mean"] < 2.0, f
        assert f["per_segment"]["thigh"]["mean"] < 6.0 and f["per_segment"]["shank"]["mean"] < 6.0, f


@pytest.mark.slow
def test_stands_for_ten_seconds_in_physics(op3: RobotModel) -> None:
    sim = Simulation(op3, seed=1)
    for _ in range(500):
        sim.command(op3.standing_q)
        sim.advance()
    assert not sim.fallen()
    assert sim.tilt() < np.deg2rad(3)
    assert sim.com_margin() > 0.02


@pytest.mark.slow
def test_retarget_balance_simulate_on_a_short_recording(op3: RobotModel, shared: Path) -> None:
    from kinemimic.sim import simulate_motion

    seq = load(shared / "data" / "msrc12" / "P1_2_3_p08.csv").only_tracked()
    seq = seq.slice(0, 240)  # 8 s
    res = Pipeline(op3).run(seq)
    assert res.balance.q.shape == (len(seq), op3.n)
    rep = simulate_motion(res.motion, op3, seed=0)
    assert not rep.fell, rep.summary()
    assert np.nanmin(rep.com_margin_m) > 0.0


def _swing_sole_heights(robot: RobotModel, res) -> np.ndarray:  # type: ignore[no-untyped-def]
    """Per single-support frame, the swing sole's centre over the support sole's plane (m)."""
    out = []
    for i in np.nonzero(res.balance.support != 0)[0]:
        s, w = ("r_sole", "l_sole") if res.balance.support[i] == 2 else ("l_sole", "r_sole")
        d = robot.kinematics(res.motion.q[i])
        R = d.site_xmat[robot.sites[s]].reshape(3, 3)
        out.append(float(R[:, 2] @ (d.site_xpos[robot.sites[w]] - d.site_xpos[robot.sites[s]])))
    return np.array(out)


@pytest.mark.slow
def test_the_swing_foot_is_held_on_the_floor_not_in_it_and_the_weight_shift_stands(
    op3: RobotModel, shared: Path
) -> None:
    """The OP3's ankle roll axis lies 19 mm from its pitch anchor along the pitch axis. Placed and levelled by
    the pitch anchors, the feet differed by that 19 mm times the sines of the two ankle rolls: on UTKinect s07
    e02, as the weight moved onto the right foot and the ankles rolled 10-16°, the held swing foot went 9 mm
    into the floor, pushed the robot over the support foot's outer edge and it fell. Placed by the ankles'
    centres (where the axes meet) the held foot stays on the floor and the robot stands."""
    from kinemimic._jit import plain
    from kinemimic.sim import simulate_motion

    seq = load(shared / "data" / "utkinect" / "joints_s07_e02.txt")
    now = Pipeline(op3)
    assert np.abs(now.balancer.params.ankle_offset[:, 1]).min() > 0.015  # the model's axes do not meet
    before = Pipeline(op3)
    p = before.balancer.params._replace(ankle_offset=np.zeros((2, 3)))
    before.balancer.params, before.balancer.params_plain = p, plain(p)
    h_before, res = _swing_sole_heights(op3, before.run(seq)), now.run(seq)
    h_now = _swing_sole_heights(op3, res)
    assert len(h_now) > 50
    assert h_before.min() < -0.006  # the old placement: the swing foot 6+ mm into the floor
    assert h_now.min() > -0.0005  # on the floor or above it
    rep = simulate_motion(res.motion, op3, seed=0)
    assert not rep.fell, rep.summary()
