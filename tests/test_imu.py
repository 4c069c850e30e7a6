"""The IMU correction (paper §5.4): the ground's inclination under the support foot, from the IMU and the pose."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from kinemimic.balance.imu import GroundTilt, ImuSettings, inside_convex, rotation_rp
from kinemimic.errors import ConfigError
from kinemimic.motion import JointCommand
from kinemimic.pipeline import ImuFeedback, Pipeline
from kinemimic.robot import RobotModel
from kinemimic.sim.closed_loop import simulate_closed_loop
from kinemimic.skeleton import SkeletonSequence
from kinemimic.sources import load
from kinemimic.sources.choreography import Body, skeleton_from_angles

ROBOT = RobotModel.load("mbot")


def _rotate(v: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``v`` rotated by the rotation vector ``w`` (Rodrigues)."""
    a = float(np.linalg.norm(w))
    if a == 0:
        return v.copy()
    k = w / a
    return v * np.cos(a) + np.cross(k, v) * np.sin(a) + k * (k @ v) * (1 - np.cos(a))


def _up_on_slope(q: np.ndarray, slope: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The world's up in the torso frame for the robot at pose ``q`` standing flat on its soles on ground tilted
    by ``slope`` (roll, pitch) rad (a rotation about an axis in the sole's plane), and that rotation vector."""
    normals, _ = GroundTilt(ROBOT).sole_normals(q)
    n = normals.sum(axis=0) / np.linalg.norm(normals.sum(axis=0))
    w = np.array([slope[0], slope[1], 0.0])
    w -= n * (n @ w)  # the ground turns about a line in the sole's plane
    return _rotate(n, -w), w


def test_rotation_rp_is_the_rotation_taking_one_direction_onto_another() -> None:
    for w in ([0.1, 0.0, 0.0], [0.0, -0.2, 0.0], [0.15, 0.1, 0.0]):
        z = np.array([0.0, 0.0, 1.0])
        np.testing.assert_allclose(rotation_rp(z, _rotate(z, np.array(w))), w[:2], atol=1e-12)
    assert rotation_rp(np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, 1.0])) == (0.0, 0.0)


def _leaning(lean_deg: float) -> np.ndarray:
    """The standing pose leaning ``lean_deg`` on both ankles (the torso turns, the soles stay flat)."""
    q = ROBOT.standing_q.copy()
    for role in ("l_ankle_pitch", "r_ankle_pitch"):
        q[ROBOT.roles[role]] += np.radians(lean_deg)
    return q


def test_inside_convex_is_the_distance_to_the_nearest_edge() -> None:
    # two 1 x 1 squares side by side, 2 apart: their hull is 1 x 4, corners in any order
    squares = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [3, 1], [3, 0], [4, 0], [4, 1]], dtype=float)
    assert inside_convex(squares, np.array([2.0, 0.5])) == pytest.approx(0.5)  # between the soles: inside
    assert inside_convex(squares, np.array([3.9, 0.4])) == pytest.approx(0.1)
    assert inside_convex(squares, np.array([2.0, 1.2])) < 0
    assert inside_convex(squares[:4], np.array([2.0, 0.5])) < 0


@pytest.mark.parametrize("lean_deg", [0.0, 3.0])
def test_ground_tilt_measures_the_slope_whatever_the_robot_leans(lean_deg: float) -> None:
    """Standing flat on a slope of 4° roll and 7° pitch, the estimate converges to the slope; leaning the
    robot on its ankles (the torso turns, the soles stay on the ground) does not change what it measures."""
    q = _leaning(lean_deg)
    up, w = _up_on_slope(q, np.radians([4.0, 7.0]))
    g = GroundTilt(ROBOT)
    first = g.update(up, q)  # the first reading has no previous pose to compare: held
    assert first == (0.0, 0.0)
    pitches = [g.update(up, q)[1] for _ in range(50)]  # one second at 50 Hz: a time constant
    assert np.all(np.diff(pitches) > 0)
    assert pitches[-1] == pytest.approx(w[1] * (1 - np.exp(-1.0)), rel=0.05)
    for _ in range(300):
        rp = g.update(up, q)
    np.testing.assert_allclose(rp, w[:2], atol=np.radians(0.05))


def test_ground_tilt_holds_while_the_robot_rocks_and_is_bounded() -> None:
    q = ROBOT.standing_q.copy()
    up, _ = _up_on_slope(q, np.radians([0.0, 6.0]))
    g = GroundTilt(ROBOT, ImuSettings(max_rate_deg_s=20.0, limit_deg=3.0))
    g.update(up, q)
    g.update(up, q)
    before = g.rp.copy()
    fast = np.radians([0.0, 30.0, 0.0])  # the gyroscope: turning at 30°/s, the robot rocks on an edge
    for _ in range(10):
        assert np.array_equal(g.update(up, q, fast), before)
    assert g.held >= 10
    for _ in range(400):
        g.update(up, q, np.zeros(3))
    assert g.rp[1] == pytest.approx(np.radians(3.0))  # the bound, short of the 6° slope


def test_ground_tilt_holds_while_the_weight_is_past_a_sole_edge() -> None:
    """Leaning 6° forward on its ankles with the world's up 10° back, the robot's COM falls past its toes:
    the soles cannot lie flat (the robot tips on their edge), so the reading says nothing of the ground."""
    q = _leaning(6.0)
    for slope_deg, moves in ((-10.0, False), (10.0, True)):
        up, _ = _up_on_slope(q, np.radians([0.0, slope_deg]))
        g = GroundTilt(ROBOT)
        for _ in range(20):
            g.update(up, q)
        assert (abs(g.rp[1]) > np.radians(1.0)) == moves
        assert (g.held == 20) == (not moves)


def test_ground_tilt_settings_are_checked() -> None:
    with pytest.raises(ConfigError, match="time_constant_s"):
        ImuSettings(time_constant_s=0.0)
    with pytest.raises(ConfigError, match="dt_s"):
        GroundTilt(ROBOT, dt_s=float("nan"))


class _StandingPipeline:
    """The real robot, always commanding its standing pose; records what the balance was given."""

    def __init__(self) -> None:
        self.robot = ROBOT
        self.mode = "show"
        self.calibration = np.zeros(ROBOT.n)
        self.imu_seen: list = []

    def step(self, skeleton, imu_rp=None):
        self.imu_seen.append(imu_rp)
        return JointCommand(t=0.0, q=ROBOT.standing_q.copy())

    def hold(self, t):
        return JointCommand(t=t, q=ROBOT.standing_q.copy(), held=True)

    def reset(self) -> None:
        self.imu_seen.append("reset")


def test_imu_feedback_passes_the_slope_to_the_balance_and_is_otherwise_the_pipeline() -> None:
    inner = _StandingPipeline()
    up, w = _up_on_slope(ROBOT.standing_q, np.radians([0.0, 5.0]))
    readings = [None, up]
    p = ImuFeedback(inner, lambda: readings[min(len(inner.imu_seen), 1)], lambda: np.zeros(3))
    p.step(None)  # no reading yet: no correction
    for _ in range(300):
        p.step(None)
    assert inner.imu_seen[0] == (0.0, 0.0)
    pitch = np.array(inner.imu_seen[1:])[:, 1]
    assert np.all(np.diff(pitch) >= 0) and pitch[-1] == pytest.approx(w[1], rel=0.01)
    p.reset()
    assert np.all(p.correction_rp == 0) and inner.imu_seen[-1] == "reset"
    p.mode = "mirror"  # the runtime's mode switch reaches the pipeline
    assert inner.mode == "mirror" and p.mode == "mirror"
    assert p.hold(1.0).held and p.robot is inner.robot


def _standing(seconds: float) -> SkeletonSequence:
    T = int(seconds * 30)
    p = skeleton_from_angles({}, Body.from_height(1.7), T)
    return SkeletonSequence(np.arange(T) / 30, p, np.full((T, 20), 2, np.int8), {"fps": 30})


@pytest.mark.slow
@pytest.mark.parametrize("tilt", [(0.0, 0.25), (0.0, -0.25)])
def test_imu_keeps_the_robot_up_on_a_slope(tilt: tuple[float, float]) -> None:
    """On a 14° slope, uphill or downhill (gravity tilted, ramped in over 2 s), the robot standing still falls
    without the IMU and stands with it, its COM well inside the feet."""
    seq = _standing(5.0)
    without = simulate_closed_loop(seq, Pipeline(ROBOT), imu=ImuSettings(enabled=False), floor_tilt_rad=tilt)
    with_imu = simulate_closed_loop(seq, Pipeline(ROBOT), imu=ImuSettings(), floor_tilt_rad=tilt)
    assert without.fell
    assert not with_imu.fell
    assert with_imu.com_margin_m[-1] > 0.02


@pytest.mark.slow
def test_imu_on_flat_ground_sees_only_backlash_and_costs_no_fall(shared: Path) -> None:
    """The first 30 s of UTKinect s05 e02 live on flat ground. A loop closed on the torso's lean (the measured
    up against the balance's V, integrated 3% a tick) made seed 0 fall at 8.7 s; the ground's inclination
    stays within the servos' backlash and the robot stands, on each of three backlash draws."""
    seq = load(shared / "data" / "utkinect" / "joints_s05_e02.txt")
    seq = seq.slice(0, int(np.searchsorted(seq.t, seq.t[0] + 30.0)))
    for seed in (0, 1, 2):
        pipe = Pipeline(ROBOT)
        seen: list = []
        step = pipe.step

        def spy(skeleton, imu_rp=None, step=step, seen=seen):
            seen.append(imu_rp)
            return step(skeleton, imu_rp=imu_rp)

        pipe.step = spy  # type: ignore[method-assign]
        rep = simulate_closed_loop(seq, pipe, seed=seed)
        assert not rep.fell, f"seed {seed} fell at {rep.fall_time_s} s"
        rp = np.degrees(np.abs(np.array(seen[1:])))
        assert 0.1 < rp.max() < 3.0  # it measured something, and no more than the backlash
