"""Fidelity per dataset and mode: every shared recording through the full pipeline (balance on), the metric of
``kinemimic.bench.metrics`` on the tracked frames, and the batch cost per frame.

Run: ``python benchmarks/fidelity_table.py [--robot mbot]``.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np


def main(argv: list[str] | None = None) -> int:
    from kinemimic.bench.metrics import fidelity
    from kinemimic.pipeline import Pipeline, PipelineSettings
    from kinemimic.robot import RobotModel
    from kinemimic.shared import RECORDINGS, recordings_of
    from kinemimic.sources import load

    ap = argparse.ArgumentParser()
    ap.add_argument("--robot", default="mbot")
    args = ap.parse_args(argv)
    try:
        found = recordings_of(list(RECORDINGS))
    except LookupError as e:
        print(f"fidelity_table: {e}", file=sys.stderr)
        return 2
    robot = RobotModel.load(args.robot)
    print("| dataset | mode | frames | fidelity mean (deg) | fidelity p95 (deg) | ms per frame (batch) |")
    print("|---|---|---|---|---|---|")
    for ds, paths in found.items():
        seqs = [load(f) for f in paths]
        for mode in ("show", "mirror"):
            errs = []
            frames = 0
            elapsed = 0.0
            pipe = Pipeline(robot, PipelineSettings().with_mode(mode))
            for seq in seqs:
                if not seq.tracked.any():
                    continue
                t0 = time.perf_counter()
                res = pipe.run(seq)
                elapsed += time.perf_counter() - t0
                frames += len(seq)
                fid = fidelity(robot, res.positions_used, res.motion.q, mode, mask=res.tracked)
                errs.append(np.concatenate(list(fid.errors_deg.values())))
            e = np.concatenate(errs)
            print(
                f"| {ds} | {mode} | {frames} | {e.mean():.1f} | {np.percentile(e, 95):.1f} | "
                f"{1000 * elapsed / frames:.3f} |",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
