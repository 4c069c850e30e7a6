"""The outputs check: every shared recording and the built-in choreography through the whole pipeline, on
every shipped robot, in both modes, with balance on and off; written to a reference file, or compared with one.

    python benchmarks/check_outputs.py --write REF.npz       # on the tree before a change
    python benchmarks/check_outputs.py --compare REF.npz     # on the tree after it: exit 1 on any difference

A difference is a joint angle that moved by more than ``--tol`` rad (default 1e-9), a stability state or a
support state that changed, or a COM that moved by more than ``--tol`` m. The recordings are the shared MSRC-12,
UTKinect, MSR Action3D and BVH files; run it on a quiet machine: about 1,300 runs take a few minutes.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from kinemimic.balance import BalanceSettings
from kinemimic.pipeline import Pipeline, PipelineSettings
from kinemimic.robot.model import RobotModel
from kinemimic.shared import RECORDINGS, recordings, shared_dir
from kinemimic.sources import load
from kinemimic.sources.choreography import choreography, demo_people

ROBOTS = ("mbot", "op3")
MODES = ("show", "mirror")


def inputs() -> list[tuple[str, object]]:
    """(name, loader) of every input: the shared recordings and the choreography for each demo person."""
    root = shared_dir()
    if root is None:
        raise SystemExit("check_outputs: the shared data folder was not found (set KINEMIMIC_SHARED)")
    items: list[tuple[str, object]] = []
    for ds in RECORDINGS:
        items += [(f"{ds}/{p.name}", p) for p in recordings(root, ds)]
    items += [(f"bvh/{p.name}", p) for p in sorted((root / "data" / "bvh").glob("*.bvh"))]
    items += [(f"choreography/{name}", body) for name, body in demo_people()]
    return items


def outputs() -> dict[str, np.ndarray]:
    """Every run's q (T, n) rad, stability and support (T,) and com (T, 3) m, keyed ``robot/mode/balance/name``."""
    seqs = {}
    for name, src in inputs():
        seqs[name] = load(src) if isinstance(src, Path) else choreography(body=src)
    out: dict[str, np.ndarray] = {}
    for robot_name in ROBOTS:
        robot = RobotModel.load(robot_name)
        for mode in MODES:
            for on in (True, False):
                s = replace(PipelineSettings(), balance=BalanceSettings(enabled=on)).with_mode(mode)
                pipe = Pipeline(robot, s)
                for name, seq in seqs.items():
                    key = f"{robot_name}/{mode}/{'on' if on else 'off'}/{name}"
                    res = pipe.run(seq)
                    out[key + "/q"] = res.motion.q
                    out[key + "/stability"] = res.motion.stability
                    out[key + "/support"] = np.asarray(res.balance.support)
                    out[key + "/com"] = res.motion.com
    return out


def compare(ref: dict[str, np.ndarray], new: dict[str, np.ndarray], tol: float) -> list[str]:
    """One line per difference (empty when the outputs agree)."""
    bad = [f"{k}: missing" for k in sorted(set(ref) - set(new))]
    bad += [f"{k}: new" for k in sorted(set(new) - set(ref))]
    for k in sorted(set(ref) & set(new)):
        a, b = ref[k], new[k]
        if a.shape != b.shape:
            bad.append(f"{k}: shape {a.shape} -> {b.shape}")
        elif a.dtype.kind == "f":
            d = float(np.max(np.abs(a - b), initial=0.0)) if a.size else 0.0
            if not d <= tol:
                bad.append(f"{k}: max difference {d:.3g}")
        elif not np.array_equal(a, b):
            bad.append(f"{k}: {int(np.sum(a != b))} frames differ")
    return bad


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--write", metavar="REF.npz", help="write the outputs to this reference file")
    g.add_argument("--compare", metavar="REF.npz", help="compare the outputs with this reference file")
    ap.add_argument("--tol", type=float, default=1e-9, help="largest allowed difference, rad and m (default 1e-9)")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    new = outputs()
    runs = len(new) // 4
    if args.write:
        np.savez_compressed(args.write, **new)
        print(f"{runs} runs written to {args.write} in {time.perf_counter() - t0:.0f} s")
        return 0
    with np.load(args.compare) as f:
        ref = {k: f[k] for k in f.files}
    bad = compare(ref, new, args.tol)
    for line in bad[:50]:
        print(line)
    print(f"{runs} runs compared in {time.perf_counter() - t0:.0f} s: {len(bad)} differences (tolerance {args.tol:g})")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
