"""The smoother presets (kinemimic.filters.smoothing) on synthetic signals against their formulas, and in the
pipeline: the live One Euro streams as it runs in batch, the offline zero-phase path keeps the gate and has no
lag on a real recording."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from kinemimic.bench.metrics import delay_s, sinusoid_delay_s
from kinemimic.errors import ConfigError
from kinemimic.filters import OneEuro, zero_phase
from kinemimic.pipeline import Pipeline, PipelineSettings
from kinemimic.robot import RobotModel


def _signal(t: np.ndarray) -> np.ndarray:
    return 0.4 * np.sin(2 * np.pi * 0.5 * t) + 0.2 * np.sin(2 * np.pi * 0.9 * t + 1.0)


def test_zero_phase_has_no_lag_and_removes_the_noise() -> None:
    rate, cut, sigma = 30.0, 3.0, 0.05
    t = np.arange(3000) / rate
    clean = _signal(t)
    noise = np.random.default_rng(0).normal(0.0, sigma, t.shape)
    y = zero_phase(np.stack([clean + noise, clean], axis=1), rate, np.array([cut, cut]))
    assert abs(delay_s(clean, y[:, 1], 1 / rate)) < 1e-3
    assert abs(delay_s(clean, y[:, 0], 1 / rate)) < 2e-3
    # the motion passes (gain above 0.99 below a third of the cut-off: 1% of its 0.6 amplitude), the ends too
    assert np.abs(y[:, 1] - clean).max() < 0.006 * 1.1
    # white noise left: its variance times the squared response's noise bandwidth, ∫|H|^4 df over fs/2; for
    # the pre-warped Butterworth |H(f)|^2 = 1 / (1 + (tan(pi f/fs) / tan(pi fc/fs))^4)
    f = np.linspace(0, rate / 2, 200001)
    h2 = 1 / (1 + (np.tan(np.pi * f / rate) / np.tan(np.pi * cut / rate)) ** 4)
    expected = sigma * math.sqrt(np.trapezoid(h2**2, f) / (rate / 2))
    assert np.std(y[:, 0] - clean) == pytest.approx(expected, rel=0.1)
    assert np.std(y[:, 0] - clean) < 0.5 * sigma


@pytest.mark.parametrize(("fc", "rate"), [(1.0, 50.0), (2.5, 30.0)])
def test_one_euro_at_rest_is_the_first_order_low_pass_of_its_formula(fc: float, rate: float) -> None:
    """With beta 0 the One Euro filter is y += a (x - y), a = 1 / (1 + 1 / (2 pi fc dt)): its delay on a 1 Hz
    sinusoid is the phase of a / (1 - (1 - a) e^{-jw}) over w, its white-noise variance a / (2 - a) of the
    input's."""
    dt = 1 / rate
    a = 1 / (1 + 1 / (2 * np.pi * fc * dt))
    w = 2 * np.pi * 1.0 * dt
    phase = math.atan2((1 - a) * math.sin(w), 1 - (1 - a) * math.cos(w))
    expected_delay = phase / (2 * np.pi)

    def filt(Q: np.ndarray, t: np.ndarray) -> np.ndarray:
        return OneEuro(np.full(Q.shape[1], fc), np.zeros(Q.shape[1])).run(Q, t)

    d, _ = sinusoid_delay_s(filt, rate, 1)
    assert d[0] == pytest.approx(expected_delay, abs=1e-4)
    sigma = 0.1
    t = np.arange(40000) * dt
    x = np.random.default_rng(1).normal(0.0, sigma, (t.shape[0], 1))
    y = filt(x, t)[200:, 0]
    assert np.var(y) == pytest.approx(sigma**2 * a / (2 - a), rel=0.05)


def test_one_euro_lags_less_when_the_joint_moves_fast() -> None:
    rate = 50.0
    t = np.arange(1000) / rate
    slow = 0.05 * np.sin(2 * np.pi * 1.0 * t)
    fast = 1.0 * np.sin(2 * np.pi * 1.0 * t)
    f = OneEuro(np.array([1.0, 1.0]), np.array([2.0, 2.0]))
    y = f.run(np.stack([slow, fast], axis=1), t)
    d_slow, d_fast = delay_s(slow, y[:, 0], 1 / rate), delay_s(fast, y[:, 1], 1 / rate)
    assert d_fast < 0.5 * d_slow
    # a step faster than the velocity limit still moves at most its cut-off's fraction per frame
    g = OneEuro(np.array([1.0]), np.array([2.0]))
    out = g.run(np.r_[np.zeros(10), np.ones(10)][:, None], np.arange(20) / rate)
    assert np.all(np.diff(out[:, 0]) >= -1e-12) and out[-1, 0] <= 1.0


def _settings(preset: str) -> PipelineSettings:
    s = PipelineSettings()
    return replace(s, filters=replace(s.filters, preset=preset))


@pytest.mark.parametrize("mode", ["show", "mirror"])
def test_one_euro_streaming_equals_batch(shared: Path, mode: str) -> None:
    from kinemimic.sources import load

    seq = load(shared / "data" / "msrc12" / "P1_2_6A_p08.csv").only_tracked().slice(0, 400)
    robot = RobotModel.load("op3")
    settings = _settings("one_euro").with_mode(mode)
    par = Pipeline(robot, settings)
    par.parallel_from = 1
    batch = par.run(seq).motion.q
    live = Pipeline(robot, settings, stream_rate_hz=seq.fps)
    stream = np.array([live.step(f).q for f in seq])
    assert np.abs(stream - batch).max() < 1e-9
    paper = Pipeline(robot, _settings("paper").with_mode(mode)).run(seq).motion.q
    assert np.abs(paper - batch).max() > 1e-3  # the preset is in effect


def test_zero_phase_pipeline_keeps_the_gate_and_has_no_lag(shared: Path) -> None:
    from kinemimic.bench.metrics import delivered
    from kinemimic.sources import load

    seq = load(shared / "data" / "msrc12" / "P2_1_11A_p12.csv").only_tracked()
    robot = RobotModel.load("mbot")
    zp = Pipeline(robot, _settings("zero_phase"))
    res = zp.run(seq)
    paper = Pipeline(robot).run(seq)
    assert res.outliers_rejected == paper.outliers_rejected  # the gate runs as before, on the skeleton
    assert np.all(res.motion.q >= robot.lower_rad - 1e-12) and np.all(res.motion.q <= robot.upper_rad + 1e-12)
    # the velocity limit still holds: no frame steps past a joint's limit
    steps = np.abs(np.diff(res.q_unbalanced, axis=0))
    assert np.all(steps <= robot.max_velocity_rad_s * np.diff(seq.t)[:, None] + 1e-9)
    t = np.asarray(seq.t)
    got = delivered(robot, [(np.asarray(seq.positions), res.motion.q, t)])
    was = delivered(robot, [(np.asarray(seq.positions), paper.motion.q, t)])
    assert abs(got["lag_ms"]["arms"]["xcorr"]) < 35 < was["lag_ms"]["arms"]["xcorr"]
    vmax = float(np.rad2deg(robot.max_velocity_rad_s.max()))
    assert max(got["smoothness"][g]["max_speed_deg_s"] for g in ("arms", "legs")) <= vmax * (1 + 1e-6)
    assert got["fidelity_deg"]["limb_mean"] <= was["fidelity_deg"]["limb_mean"]
    with pytest.raises(ConfigError, match="zero_phase"):
        zp.step(next(iter(seq)))


def test_unknown_preset_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match="preset"):
        Pipeline(RobotModel.load("mbot"), _settings("spline"))


def test_retarget_summary_reports_smoothness_and_lag(shared: Path, tmp_path: Path) -> None:
    from kinemimic.batch.work import retarget_file

    src = shared / "data" / "msrc12" / "P2_1_11A_p12.csv"
    robot = RobotModel.load("op3")
    out = {p: retarget_file(src, tmp_path / f"{p}.npz", robot, _settings(p)).summary for p in ("paper", "zero_phase")}
    for s in out.values():
        assert set(s["smoothness"]) >= {"arms", "legs", "max_step_deg"}
        assert s["smoothness"]["arms"]["acc_rms_deg_s2"] > 0
    assert out["zero_phase"]["filter"] == "zero_phase"
    assert abs(out["zero_phase"]["lag_ms"]["arms"]["xcorr"]) < out["paper"]["lag_ms"]["arms"]["xcorr"]


def test_auto_smooths_by_the_source() -> None:
    from kinemimic.filters import FilterSettings, for_source

    f = FilterSettings(preset="auto")
    clean = for_source(f, "bvh")
    assert clean.preset == "zero_phase" and clean.zero_phase_hz == f.clean_hz
    # less smoothing than for a sensor, in every group
    assert all(c > z for c, z in zip(f.clean_hz, f.zero_phase_hz, strict=True))
    for fmt in ("msrc12", "utkinect", "ntu-rgbd", "video", None):
        assert for_source(f, fmt).preset == "paper"
    assert for_source(FilterSettings(preset="one_euro"), "bvh").preset == "one_euro"  # a chosen preset stays


@pytest.mark.slow
def test_retarget_smooths_motion_capture_little_and_a_kinect_recording_as_the_paper(
    shared: Path, tmp_path: Path, capsys
) -> None:  # type: ignore[no-untyped-def]
    """A BVH capture has no sensor noise: by default (``--filter auto``) it is smoothed at 8/4/2 Hz without lag,
    and the robot follows it more closely than through the paper's average; a Kinect recording gets the
    paper's average as before, to the bit."""
    import json

    from kinemimic.cli import main
    from kinemimic.motion import Motion

    def run(src: Path, name: str, *extra: str) -> dict:
        capsys.readouterr()
        assert main(["retarget", str(src), "-o", str(tmp_path / f"{name}.npz"), "--json", *extra]) == 0
        return json.loads(capsys.readouterr().out)

    bvh = shared / "data" / "bvh" / "bandai_dataset-1_punch_normal_001.bvh"
    auto, paper = run(bvh, "auto", "--no-balance"), run(bvh, "paper", "--no-balance", "--filter", "paper")
    assert auto["filter"] == "zero_phase" and paper["filter"] == "paper"
    assert auto["fidelity_deg"]["mean"] < paper["fidelity_deg"]["mean"] - 2.0
    legs = auto["fidelity_deg"]["per_segment"]["thigh"]["mean"]
    assert legs < 0.5 * paper["fidelity_deg"]["per_segment"]["thigh"]["mean"]
    assert abs(auto["lag_ms"]["arms"]["xcorr"]) < abs(paper["lag_ms"]["arms"]["xcorr"])
    kin = shared / "data" / "msrc12" / "P2_1_11A_p12.csv"
    a, p = run(kin, "kin_auto"), run(kin, "kin_paper", "--filter", "paper")
    assert a["filter"] == p["filter"] == "paper"
    np.testing.assert_array_equal(Motion.load(tmp_path / "kin_auto.npz").q, Motion.load(tmp_path / "kin_paper.npz").q)
