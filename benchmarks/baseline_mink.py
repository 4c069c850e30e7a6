"""The sweep that chose the optimization baseline's weights (kinemimic.bench.baseline.BaselineSettings defaults).

Run: ``python benchmarks/baseline_mink.py [--robot R ...] [--files F.csv ...] [--stride 3] [--json OUT]``.

For each setting of a small grid (hand cost, ankle cost, posture cost, damping; elbow and knee costs 1), the
baseline retargets every ``stride``-th tracked frame of the given MSRC-12 recordings (default two: one arm
gesture set per subject group, P1_2_5_p08 and P3_1_9_p10), each from a fresh start, and its fidelity is the
mean over the eight limb segments of :func:`kinemimic.bench.metrics.fidelity`. Prints one line per setting and the
best five per robot. Tuned for fidelity only: the iteration count is printed, not optimised.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys

import numpy as np

GRID = {
    "hand_cost": (0.2, 0.3, 0.5, 1.0),
    "ankle_cost": (0.3, 1.0),
    "posture_cost": (1e-3, 1e-2),
    "damping": (1e-4, 1e-2),
}


def main(argv: list[str] | None = None) -> int:
    from kinemimic.bench import LIMB_SEGMENTS, load_robot
    from kinemimic.bench.baseline import BaselineSettings, MinkBaseline
    from kinemimic.bench.metrics import fidelity
    from kinemimic.shared import shared_dir
    from kinemimic.sources import load

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", action="extend", nargs="+", metavar="R")
    ap.add_argument("--files", nargs="+", default=["P1_2_5_p08.csv", "P3_1_9_p10.csv"])
    ap.add_argument("--stride", type=int, default=3)
    ap.add_argument("--json", metavar="OUT")
    args = ap.parse_args(argv)
    root = shared_dir()
    if root is None:
        print("shared data folder not found: set KINEMIMIC_SHARED", file=sys.stderr)
        return 2
    Ps = [np.asarray(load(root / "data" / "msrc12" / f).only_tracked().positions)[:: args.stride] for f in args.files]
    out: dict[str, list[dict[str, object]]] = {}
    for name in args.robot or ["mbot", "op3"]:
        robot = load_robot(name)
        rows = []
        for values in itertools.product(*GRID.values()):
            setting = dict(zip(GRID, values, strict=True))
            errs, its = [], []
            for P in Ps:
                bl = MinkBaseline(robot, BaselineSettings(**setting))  # type: ignore[arg-type]
                Q, _ = bl.run(P)
                errs.append(fidelity(robot, P, Q).errors_deg)
                its += bl.iterations
            mean = float(np.mean(np.concatenate([e[s] for e in errs for s in LIMB_SEGMENTS])))
            row = {
                "robot": robot.name,
                **setting,
                "fidelity_deg": round(mean, 2),
                "iterations": round(float(np.mean(its)), 2),
            }
            rows.append(row)
            print(json.dumps(row), flush=True)
        rows.sort(key=lambda r: float(r["fidelity_deg"]))  # type: ignore[arg-type]
        print(f"best for {robot.name}:")
        for r in rows[:5]:
            print("  ", json.dumps(r))
        out[robot.name] = rows
    if args.json:
        from kinemimic.atomic import write_json

        write_json(args.json, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
