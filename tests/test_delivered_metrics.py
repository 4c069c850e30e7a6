"""The delivered-motion metrics (kinemimic.bench.metrics): smoothness and lag recover what synthetic signals
were built with."""

from __future__ import annotations

import numpy as np
import pytest

from kinemimic.bench.metrics import (
    delay_s,
    filter_delay_ms,
    segment_lag_ms,
    sinusoid_delay_s,
    smoothness,
)
from kinemimic.filters import FilterSettings, MovingAverage


def test_smoothness_recovers_known_acceleration_jerk_and_step() -> None:
    dt = 1 / 30
    t = np.arange(90) * dt
    a_deg, j_deg = 120.0, 900.0
    Q = np.zeros((90, 3))
    Q[:, 0] = np.deg2rad(0.5 * a_deg * t**2)  # constant acceleration, no jerk
    Q[:, 1] = np.deg2rad(j_deg * t**3 / 6)  # constant jerk
    Q[40:, 2] = np.deg2rad(7.0)  # one step of 7 degrees
    groups = {"arms": np.array([True, False, False]), "legs": np.array([False, True, False]),
              "trunk": np.array([False, False, True])}  # fmt: skip
    s = smoothness([(Q, t)], groups)
    assert s["arms"]["acc_rms_deg_s2"] == pytest.approx(a_deg, rel=1e-3)
    assert s["arms"]["jerk_rms_deg_s3"] == pytest.approx(0.0, abs=1e-3)
    assert s["legs"]["jerk_rms_deg_s3"] == pytest.approx(j_deg, rel=1e-3)
    assert s["trunk"]["max_step_deg"] == pytest.approx(7.0)
    assert s["trunk"]["max_speed_deg_s"] == pytest.approx(7.0 * 30)
    assert s["arms"]["max_speed_deg_s"] == pytest.approx(a_deg * (t[-1] + t[-2]) / 2, rel=1e-3)
    assert s["max_step_deg"] == max(s[g]["max_step_deg"] for g in groups)
    # two recordings are never differenced across: a jump between them is no step
    s2 = smoothness([(Q[:, :1], t), (Q[:, :1] + 1.0, t)], {"arms": np.array([True])})
    assert s2["arms"]["acc_rms_deg_s2"] == pytest.approx(a_deg, rel=1e-3)
    assert s2["max_step_deg"] == s["arms"]["max_step_deg"]
    # frames dropped (uneven spacing) are no spike: the same acceleration and jerk
    keep = np.ones(90, bool)
    keep[[10, 11, 40, 63]] = False
    s3 = smoothness([(Q[keep], t[keep])], groups)
    assert s3["arms"]["acc_rms_deg_s2"] == pytest.approx(a_deg, rel=1e-6)
    assert s3["legs"]["jerk_rms_deg_s3"] == pytest.approx(j_deg, rel=1e-6)


@pytest.mark.parametrize("delay", [0.0, 0.1, 0.237, -0.05])
def test_cross_correlation_recovers_a_known_delay(delay: float) -> None:
    rng = np.random.default_rng(3)
    dt = 1 / 30
    t = np.arange(600) * dt
    freqs, phases = rng.uniform(0.2, 1.5, 6), rng.uniform(0, 2 * np.pi, 6)

    def sig(tt: np.ndarray) -> np.ndarray:
        return np.sum(np.sin(2 * np.pi * freqs * tt[:, None] + phases), axis=1)

    x, y = sig(t), sig(t - delay)  # y is x, later by ``delay``
    assert delay_s(x, y, dt) == pytest.approx(delay, abs=0.004)


def test_segment_lag_of_delayed_directions() -> None:
    dt = 1 / 30
    t = np.arange(450) * dt

    def dirs(tt: np.ndarray) -> np.ndarray:
        a = 0.8 * np.sin(2 * np.pi * 0.7 * tt) + 0.3 * np.sin(2 * np.pi * 0.23 * tt)
        return np.stack([np.sin(a), -np.cos(a), 0.1 * np.sin(2 * np.pi * 0.4 * tt)], axis=1)

    human = {"l_upper_arm": dirs(t), "l_thigh": dirs(t), "trunk": dirs(t)}
    robot = {"l_upper_arm": dirs(t - 0.1), "l_thigh": dirs(t - 0.3), "trunk": np.tile([1.0, 0, 0], (450, 1))}
    lag = segment_lag_ms([(human, robot, dt)])
    assert lag["arms"] == pytest.approx(100, abs=5)
    assert lag["legs"] == pytest.approx(300, abs=5)
    assert lag["trunk"] is None  # a segment that never moves aligns with nothing


@pytest.mark.parametrize(("window", "rate"), [(6, 30.0), (10, 50.0), (18, 30.0)])
def test_sinusoid_delay_of_a_moving_average_is_its_group_delay(window: int, rate: float) -> None:
    def filt(Q: np.ndarray, _t: np.ndarray) -> np.ndarray:
        return MovingAverage(window).run(Q)

    d, gain = sinusoid_delay_s(filt, rate, 2)
    assert d == pytest.approx((window - 1) / (2 * rate), abs=1e-6)
    # the moving average's gain at 1 Hz: |sin(pi f N / fs) / (N sin(pi f / fs))|
    assert gain == pytest.approx(abs(np.sin(np.pi * window / rate) / (window * np.sin(np.pi / rate))), abs=1e-3)


def test_filter_delay_of_the_paper_preset(shared) -> None:  # noqa: ANN001
    from kinemimic.robot import RobotModel

    robot = RobotModel.load("mbot")
    d = filter_delay_ms(robot, FilterSettings(), 50.0)
    # 0.2 s, 0.6 s and 1 s windows at 50 Hz: 10, 30 and 50 samples, (N - 1) / 2 samples late
    assert d["arms"] == pytest.approx(90.0, abs=0.1)
    assert d["legs"] == pytest.approx(290.0, abs=0.1)
    # the trunk's 1 s window removes a 1 Hz sinusoid altogether: no phase to measure
    assert d["trunk"] is None
    assert d["gain"]["trunk"] < 0.05
    assert filter_delay_ms(robot, FilterSettings(preset="zero_phase"), 30.0)["arms"] == pytest.approx(0, abs=0.5)


def test_jumps_count_frames_faster_than_two_turns_a_second() -> None:
    from kinemimic.bench.metrics import jumps

    t = np.arange(60) / 30.0
    q = np.zeros((60, 3))
    q[:, 0] = np.deg2rad(20.0) * np.arange(60)  # 600 deg/s: fast, not a jump
    q[30:, 1] = np.deg2rad(90.0)  # a branch switch: 90 deg in one frame
    q[:, 2] = np.deg2rad(179.0 + 2.0 * (np.arange(60) % 2))  # across +-180 deg: 2 deg steps once wrapped
    j = jumps(q, t)
    assert j == {"frames": 1, "per_joint": {1: 1}}
    assert jumps(q, t, np.array([True, False, True]))["frames"] == 0
    q[30, 0] += np.deg2rad(60.0)  # two joints jump in one frame (it counts once), one on the way back
    assert jumps(q, t)["frames"] == 2


@pytest.mark.slow
def test_retarget_reports_the_closed_forms_jumps_and_the_robot_gets_none(shared, tmp_path) -> None:  # noqa: ANN001
    """The closed form's arms jump between frames (Kinect noise near a straight elbow, branch switches); what
    reaches the robot is bounded by the servos' velocity limits (300 deg/s on the M-bot), so never a jump."""
    from kinemimic.batch.work import retarget_file
    from kinemimic.pipeline import PipelineSettings
    from kinemimic.robot import RobotModel

    s = retarget_file(shared / "data" / "msrc12" / "P1_2_3_p08.csv", tmp_path / "m.npz", RobotModel.load("mbot"),
                      PipelineSettings()).summary  # fmt: skip
    assert s["arm_jumps"]["retarget"] > 0
    assert s["arm_jumps"]["delivered"] == 0
