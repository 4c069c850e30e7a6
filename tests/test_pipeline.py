"""The fused pipeline: the parallel batch driver, the sequential one and streaming give the same commands."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from kinemimic.balance import BalanceSettings, Stance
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
