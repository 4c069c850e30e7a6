"""Every shared recording converts in both modes: no NaN, every angle inside its limit, the velocity limit held,
and a fidelity report."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from kinemimic.bench.metrics import fidelity
from kinemimic.pipeline import Pipeline, PipelineSettings
from kinemimic.robot import RobotModel
from kinemimic.shared import RECORDINGS, recordings
from kinemimic.sources import load

ROBOT = RobotModel.load("mbot")


@pytest.mark.parametrize("mode", ["show", "mirror"])
@pytest.mark.parametrize("ds", list(RECORDINGS))
def test_every_recording_converts(shared: Path, ds: str, mode: str) -> None:
    files = recordings(shared, ds)
    assert files, f"no {ds} files"
    pipe = Pipeline(ROBOT, PipelineSettings().with_mode(mode))
    means = []
    for f in files:
        seq = load(f)
        if not seq.tracked.any():
            continue
        res = pipe.run(seq)
        q = res.motion.q
        assert np.all(np.isfinite(q)), f.name
        assert np.all(q >= ROBOT.lower_rad - 1e-9) and np.all(q <= ROBOT.upper_rad + 1e-9), f.name
        # the velocity limit holds on every joint the balance stage does not set
        ankles = [
            ROBOT.roles[r]
            for r in (
                "l_ankle_pitch",
                "l_ankle_roll",
                "r_ankle_pitch",
                "r_ankle_roll",
                "l_hip_pitch",
                "l_knee",
                "r_hip_pitch",
                "r_knee",
            )
        ]
        others = np.setdiff1d(np.arange(ROBOT.n), ankles)
        dt = np.diff(res.motion.t)[:, None]
        speed = np.abs(np.diff(res.q_unbalanced[:, others], axis=0)) / np.maximum(dt, 1e-9)
        assert np.all(speed <= ROBOT.max_velocity_rad_s[others] * (1 + 1e-6) + 1e-6), f.name
        fid = fidelity(ROBOT, res.positions_used[::4], q[::4], mode, mask=res.tracked[::4]).summary()
        assert np.isfinite(fid["mean"]) and set(fid["per_segment"]) >= {
            "upper_arm",
            "forearm",
            "thigh",
            "shank",
        }
        means.append(fid["mean"])
    # a sanity bound on the whole dataset: the imitation resembles the operator
    assert np.mean(means) < 25.0
