"""The fused pipeline: the parallel batch driver, the sequential one and streaming give the same commands."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from kinemimic.balance import BalanceSettings, Stance
from kinemimic.errors import ConfigError
from kinemimic.pipeline import Pipeline, PipelineSettings
from kinemimic.robot import RobotModel


@pytest.mark.parametrize("mode", ["show", "mirror"])
def test_parallel_batch_equals_sequential_batch_and_streaming(shared: Path, mode: str) -> None:
    from kinemimic.sources import load

    seq = load(shared / "data" / "msrc12" / "P1_2_6A_p08.csv").slice(0, 600)  # leading untracked frames too
    robot = RobotModel.load("mbot")
    settings = PipelineSettings().with_mode(mode)
    par = Pipeline(robot, settings)
    par.parallel_from = 1
    seq_ = Pipeline(robot, settings)
    seq_.parallel_from = 10**9
    a, b = par.run(seq), seq_.run(seq)
    assert np.array_equal(a.motion.q, b.motion.q)
    assert np.array_equal(a.balance.com, b.balance.com)
    assert a.outliers_rejected == b.outliers_rejected
    # a live run from the first tracked frame on: the same commands, to rounding
    tracked = seq.only_tracked()
    live = Pipeline(robot, settings, stream_rate_hz=seq.fps)
    stream = np.array([live.step(f).q for f in tracked])
    first = int(np.argmax(seq.tracked))
    batch = Pipeline(robot, settings).run(seq.slice(first)).motion.q
    assert np.abs(stream - batch[seq.slice(first).tracked]).max() < 1e-9


def test_front_kernel_com_is_the_models(shared: Path) -> None:
    """The COM the fused kernel computes per frame is the model's (eq. 2), at the filtered pose (the balance
    stage's own leg changes off, which recompute it for the changed pose)."""
    from kinemimic.sources import load

    robot = RobotModel.load("op3")
    bal = BalanceSettings(stance=Stance(max_step_m=None, rate_m_s=None))
    seq = load(shared / "data" / "msrc12" / "P3_1_9A_p13.csv").slice(0, 200)
    res = Pipeline(robot, replace(PipelineSettings(), balance=bal)).run(seq)
    com = np.array([robot.com(q) for q in res.q_unbalanced[::20]])
    assert np.abs(com - res.balance.com[::20]).max() < 1e-9


def test_a_pipeline_told_its_step_rate_mid_stream_carries_on_as_one_sized_for_it(shared: Path) -> None:
    """Stepped at 30 Hz while sized for 50 Hz, the moving averages span 10 samples (0.33 s, not 0.2 s); told
    the rate after 200 frames, the pipeline keeps the newest samples, its averages are at once those of one
    sized for 30 Hz from the start, and (balance off) its commands are too once its velocity limit has caught
    up; with balance on, the robot's state carries the difference a little longer."""
    from kinemimic.sources import load

    seq = load(shared / "data" / "msrc12" / "P1_2_6A_p08.csv").only_tracked().slice(0, 500)
    robot = RobotModel.load("mbot")
    for balance in (False, True):
        s = replace(PipelineSettings(), balance=BalanceSettings(enabled=balance))
        right = Pipeline(robot, s, stream_rate_hz=seq.fps)
        told = Pipeline(robot, s, stream_rate_hz=50.0)
        wrong = Pipeline(robot, s, stream_rate_hz=50.0)
        assert told._avg.window > right._avg.window
        q_right, q_told, q_wrong = [], [], []
        for i, f in enumerate(seq):
            if i == 200:
                told.set_step_rate(seq.fps)
            q_right.append(right.step(f).q)
            q_told.append(told.step(f).q)
            q_wrong.append(wrong.step(f).q)
        d_told = np.abs(np.array(q_told) - np.array(q_right))
        d_wrong = np.abs(np.array(q_wrong) - np.array(q_right))
        assert d_wrong[200:].max() > 1e-2  # the windows matter: the check can fail
        if not balance:
            assert d_told[230:].max() < 1e-9
        assert d_told[-100:].mean() < 0.2 * d_wrong[-100:].mean()
        assert told.stream_rate_hz == seq.fps
    with pytest.raises(ConfigError):
        told.set_step_rate(0.0)
