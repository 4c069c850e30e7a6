"""Falls per action segment of UTKinect-Action3D: each labelled action retargeted and replayed on its own
(a whole sequence ends at its first fall, so later actions would go untested).

Run: ``python benchmarks/falls_segments.py [--balance JSON]`` (BalanceSettings fields, nested by group, e.g.
``'{"single": {"handover_s": 0.8}}'``).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict

import numpy as np


def main(argv: list[str] | None = None) -> int:
    from dataclasses import replace

    from kinemimic.balance import BalanceSettings, settings_from_dict
    from kinemimic.pipeline import Pipeline, PipelineSettings
    from kinemimic.robot import RobotModel
    from kinemimic.shared import shared_dir
    from kinemimic.sim import simulate_motion
    from kinemimic.sources import load, split_segments

    ap = argparse.ArgumentParser()
    ap.add_argument("--balance", default="{}", help="BalanceSettings fields (JSON)")
    args = ap.parse_args(argv)
    settings = replace(PipelineSettings(), balance=settings_from_dict(BalanceSettings(), json.loads(args.balance)))
    root = shared_dir()
    if root is None:
        print("shared data folder not found", file=sys.stderr)
        return 2
    robot = RobotModel.load("mbot")
    falls: dict[str, list[bool]] = defaultdict(list)
    for f in sorted((root / "data" / "utkinect").glob("joints_*.txt")):
        for label, seg in split_segments(load(f)):
            if len(seg) < 4 or not seg.tracked.any():
                continue
            res = Pipeline(robot, settings).run(seg)
            falls[label].append(simulate_motion(res.motion, robot, seed=0).fell)
    print("| action | segments | falls, balance on |")
    print("|---|---|---|")
    for label, v in sorted(falls.items()):
        print(f"| {label} | {len(v)} | {int(np.sum(v))} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
