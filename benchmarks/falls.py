"""Falls table: every shared recording retargeted with balance on and off and replayed in MuJoCo physics.

Run: ``python benchmarks/falls.py [--datasets msrc12,utkinect,msr-action3d] [--robot mbot] [--seeds 0,1,2]
[--json OUT] [--rate HZ] [--filter paper|one_euro|zero_phase]``;
``--balance '{"single": {"handover_s": 0.8}}'`` overrides BalanceSettings fields
(JSON, nested by group) for the balance-on run; ``--rate 50`` resamples each recording to the live loop's rate
first (positions interpolated between frames, as the loop does; UTKinect's whole sequences keep only 5-8 frames
a second). Each seed is one draw of the servos' backlash; with several, the falls columns give the falls per
seed and the margins and fidelity are the first seed's.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from multiprocessing import Pool
from pathlib import Path

import numpy as np


def _med(rows: list[dict], key: str, field: str) -> float:
    v = [x[key][field] for x in rows if x[key][field] is not None]
    return float(np.median(v)) if v else float("nan")


def one(job: tuple[str, str, str, str, str, list[int], float, str]) -> dict:
    """One recording ``(dataset, path, robot, mode, balance JSON, seeds, rate, filter preset)`` with balance on
    and off (rate 0: as recorded)."""
    from kinemimic.balance import BalanceSettings, settings_from_dict
    from kinemimic.bench.metrics import fidelity
    from kinemimic.pipeline import Pipeline, PipelineSettings
    from kinemimic.robot import RobotModel
    from kinemimic.sim import simulate_motion
    from kinemimic.sources import load

    ds, path, robot_name, mode, balance, seeds, rate, preset = job
    robot = RobotModel.load(robot_name)
    seq = load(path)
    if rate > 0:
        seq = seq.resampled(rate)
    row: dict = {"dataset": ds, "file": Path(path).name, "frames": len(seq)}
    for bal in (True, False):
        kw = json.loads(balance) if bal else {}
        s = replace(PipelineSettings().with_mode(mode), balance=settings_from_dict(BalanceSettings(enabled=bal), kw))
        s = replace(s, filters=replace(s.filters, preset=preset))
        res = Pipeline(robot, s).run(seq)
        rep = simulate_motion(res.motion, robot, seed=seeds[0])
        more = [simulate_motion(res.motion, robot, seed=sd).fell for sd in seeds[1:]]
        fid = fidelity(robot, res.positions_used, res.motion.q, mode, mask=res.tracked).summary()
        m = rep.com_margin_m[np.isfinite(rep.com_margin_m)]
        row["on" if bal else "off"] = {
            "fell": rep.fell,
            "fell_per_seed": [rep.fell, *more],
            "fall_time_s": rep.fall_time_s,
            "fidelity_mean": fid["mean"],
            "margin_p5_mm": float(np.percentile(m, 5) * 1000) if len(m) else None,
            "margin_min_mm": float(m.min() * 1000) if len(m) else None,
            "corrected": int(np.sum(res.motion.stability == 2)),
            "model_margin_p5_mm": float(np.percentile(res.balance.margin_m, 5) * 1000),
        }
    return row


def main(argv: list[str] | None = None) -> int:
    from kinemimic.shared import recordings_of

    ap = argparse.ArgumentParser()
    ap.add_argument("--datasets", default="msrc12,utkinect,msr-action3d")
    ap.add_argument("--robot", default="mbot")
    ap.add_argument("--mode", default="show")
    ap.add_argument("--limit", type=int, default=0, help="at most this many files per dataset")
    ap.add_argument("--json", help="write the per-file results here")
    ap.add_argument("--balance", default="{}", help="BalanceSettings fields (JSON) for the balance-on run")
    ap.add_argument("--seeds", default="0", help="backlash draws, comma-separated")
    ap.add_argument("--jobs", type=int, default=2, help="recordings processed at once")
    ap.add_argument("--filter", default="paper", choices=("paper", "one_euro", "zero_phase"), help="smoother")
    ap.add_argument("--rate", type=float, default=0.0, help="resample every recording to this rate, Hz (0: as is)")
    args = ap.parse_args(argv)
    if args.rate < 0:
        print(f"falls: --rate must be >= 0, got {args.rate}", file=sys.stderr)
        return 2
    try:
        found = recordings_of(args.datasets.split(","))
    except LookupError as e:
        print(f"falls: --datasets: {e}", file=sys.stderr)
        return 2
    seeds = [int(x) for x in args.seeds.split(",")]
    jobs = []
    for ds, files in found.items():
        if args.limit:
            files = files[: args.limit]
        jobs += [(ds, str(f), args.robot, args.mode, args.balance, seeds, args.rate, args.filter) for f in files]
    rows = []
    t0 = time.perf_counter()
    with Pool(args.jobs) as pool:
        for row in pool.imap(one, jobs):
            rows.append(row)
            print(
                f"{row['dataset']:13s} {row['file']:32s} on: {'FELL' if row['on']['fell'] else 'ok  '} "
                f"off: {'FELL' if row['off']['fell'] else 'ok  '} fid on {row['on']['fidelity_mean']:.1f} "
                f"off {row['off']['fidelity_mean']:.1f}",
                flush=True,
            )
    print(
        "\n| dataset | files | falls, balance on | falls, balance off | fidelity on | fidelity off "
        "| COM margin p5 on / off, mm (median over files) | model margin p5 on, mm |"
    )
    print("|---|---|---|---|---|---|---|---|")

    def falls(r: list[dict], key: str) -> str:
        per = [sum(x[key]["fell_per_seed"][k] for x in r) for k in range(len(seeds))]
        return " / ".join(map(str, per)) + (
            f" (any: {sum(any(x[key]['fell_per_seed']) for x in r)})" if len(seeds) > 1 else ""
        )

    for ds in args.datasets.split(","):
        r = [x for x in rows if x["dataset"] == ds]
        if not r:
            continue
        print(
            f"| {ds} | {len(r)} | {falls(r, 'on')} | {falls(r, 'off')} | "
            f"{np.mean([x['on']['fidelity_mean'] for x in r]):.1f} | "
            f"{np.mean([x['off']['fidelity_mean'] for x in r]):.1f} | "
            f"{_med(r, 'on', 'margin_p5_mm'):.0f} / {_med(r, 'off', 'margin_p5_mm'):.0f} | "
            f"{_med(r, 'on', 'model_margin_p5_mm'):.0f} |"
        )
    print(f"\n{time.perf_counter() - t0:.0f} s")
    if args.json:
        from kinemimic.atomic import write_json

        write_json(args.json, rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
