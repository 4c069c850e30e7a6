"""``kinemimic batch INPUT... --out DIR``: whole datasets to motions, with physics checks, on Dask."""

from __future__ import annotations

import argparse
import sys

from kinemimic.commands._common import add_filter, add_pipeline, emit_json
from kinemimic.errors import ConfigError
from kinemimic.motion import MODES


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "batch",
        help="every recording under folders or globs, for several robots and modes, on Dask (table + report)",
        description="Retarget every recording under the inputs for each robot and mode, optionally check each "
        "motion in physics, on a local Dask cluster or an existing one. Writes DIR/motions/ (mirroring the "
        "inputs), DIR/results.parquet and .csv, DIR/report/index.html. A rerun does only what is missing or "
        "stale. Exit code 1 when any file failed.",
    )
    p.add_argument("inputs", nargs="+", metavar="INPUT", help="recording files, folders (searched), globs")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--robot", nargs="+", default=["mbot"], metavar="R", help="robots (mbot, op3, or profile paths)")
    p.add_argument("--simulate", action="store_true", help="replay every motion in MuJoCo physics")
    p.add_argument("--seed", type=int, default=0, help="seed of the servo backlash draw in physics")
    p.add_argument("--body", metavar="ID|INDEX", help="which body of multi-body recordings (default: operator rule)")
    p.add_argument("--scheduler", metavar="ADDR", help="an existing Dask scheduler (tcp://HOST:PORT)")
    p.add_argument("--workers", type=int, help="local cluster: worker processes (default: this machine's cores)")
    p.add_argument("--chunk", type=int, help="jobs per Dask task (default: 1, more beyond 20 000 jobs)")
    p.add_argument("--mjcf", metavar="PATH", help="the robot's MJCF (with a single --robot)")
    p.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    add_filter(p)
    add_pipeline(p)
    # --mode here also takes "both"
    for a in p._actions:
        if a.dest == "mode":
            a.choices = (*MODES, "both")
            a.help = "show, mirror or both (default show)"
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from kinemimic.batch.report import summary_table
    from kinemimic.batch.runner import run_batch

    if args.workers is not None and args.workers < 1:
        raise ConfigError(f"--workers {args.workers}: must be at least 1")
    if args.chunk is not None and args.chunk < 1:
        raise ConfigError(f"--chunk {args.chunk}: must be at least 1")
    if args.mjcf and len(args.robot) > 1:
        raise ConfigError("--mjcf: only with a single --robot")
    modes = list(MODES) if args.mode == "both" else [args.mode]
    options = {
        "window": args.window,
        "leg_window": args.leg_window,
        "trunk_window": args.trunk_window,
        "no_balance": args.no_balance,
        "calibration": args.calibration,
        "mjcf": args.mjcf,
        "body": args.body,
        "simulate": args.simulate,
        "seed": args.seed,
        "filter": args.filter,
    }
    # Bad options fail here, once, not as one error row per file.
    from kinemimic.commands._common import pipeline_settings

    pipeline_settings(argparse.Namespace(**{**options, "mode": modes[0]}))
    try:
        res = run_batch(args.inputs, args.out, args.robot, modes, options, args.scheduler, args.workers, args.chunk)
    except KeyboardInterrupt:
        print("batch: interrupted; run it again to finish (done jobs are kept)", file=sys.stderr)
        return 130
    summary = {
        "jobs": len(res.rows),
        "done": res.done,
        "reused": res.reused,
        "failed": res.failed,
        "workers": res.workers,
        "wall_s": round(res.wall_s, 3),
        "files": res.files,
        "per_dataset": summary_table(res.rows),
        "errors": [
            {"file": r["file"], "robot": r["robot"], "mode": r["mode"], "error": r["error"]}
            for r in res.rows
            if r["status"] != "ok"
        ],  # fmt: skip
    }
    if args.json:
        emit_json(summary)
    else:
        print(
            f"batch: {summary['jobs']} jobs, {res.done} done now, {res.reused} up to date, {res.failed} failed, "
            f"{res.wall_s:.1f} s -> {args.out}"
        )
        for e in summary["errors"][:20]:
            print(f"  failed: {e['error']}", file=sys.stderr)
        if res.files.get("report"):
            print(f"  report {res.files['report']}")
    return 1 if res.failed else 0
