"""Where the closed form's arm jumps come from: on every MSRC-12 recording, the frames where an arm joint of the
retargeting's own output (clamped to the limits, before any smoothing) moves faster than
``kinemimic.bench.metrics.JUMP_DEG_S`` (:func:`kinemimic.bench.metrics.jump_steps`), how many of them coincide
with a change of solution branch, and which joints jump.

Run: ``python benchmarks/arm_jumps.py [--robot mbot|op3] [--data DIR]``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def main(argv: list[str] | None = None) -> int:
    from kinemimic.bench.metrics import joint_groups, jump_steps
    from kinemimic.bench.speed import BenchSettings, load_robot, recordings
    from kinemimic.retarget import Retargeter

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default="mbot")
    ap.add_argument("--data", type=Path, default=None, help="a folder of MSRC-12 .csv files")
    a = ap.parse_args(argv)
    robot = load_robot(a.robot)
    arms = joint_groups(robot)["arms"]
    rt = Retargeter(robot)
    frames = jump_frames = with_branch = 0
    per_joint = np.zeros(int(arms.sum()), np.int64)
    for _, seq in recordings(BenchSettings(data_dir=a.data)):
        r = rt.solve(np.asarray(seq.positions))
        fast = jump_steps(robot.clip(r.q), np.asarray(seq.t), arms)
        jump = fast.any(axis=1)
        branch = (np.diff(r.branch.astype(np.int64), axis=0) != 0).any(axis=1)
        frames += len(r.q)
        jump_frames += int(jump.sum())
        with_branch += int((jump & branch).sum())
        per_joint += fast.sum(axis=0)
    names = [n for n, m in zip(robot.joint_names, arms, strict=True) if m]
    out = {
        "robot": robot.name,
        "frames": frames,
        "arm_jump_frames": jump_frames,
        "with_a_branch_change": with_branch,
        "per_arm_joint": {n: int(c) for n, c in zip(names, per_joint, strict=True)},
    }
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
