"""``kinemimic bench``: the pipeline against the optimization baseline and the floors, in one run."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from kinemimic.commands._common import emit_json


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "bench",
        help="time and fidelity of the pipeline against the optimization baseline (mink) and the floors",
        description="Streaming cost (Pipeline.step p50/p99), batch throughput (Pipeline.run), the GMR-style "
        "mink baseline's time and fidelity, the numpy floor and the structural fidelity floor, "
        "per robot, on the same MSRC-12 frames. Needs the bench extra (mink, daqp).",
    )
    p.add_argument(
        "--robot",
        action="extend",
        nargs="+",
        metavar="R",
        help="robots to measure: shipped names or profile paths (default: mbot, and op3 when its MJCF is found)",
    )
    p.add_argument("--files", type=int, metavar="N", help="use the first N recordings (default: all)")
    p.add_argument("--frames", type=int, metavar="N", help="keep the first N tracked frames of each recording")
    p.add_argument(
        "--floor-frames",
        type=int,
        metavar="N",
        help="frames of the structural floor's subsample (default 400; 24 with --quick)",
    )
    p.add_argument("--data", metavar="DIR", help="folder of MSRC-12 .csv recordings (default: the shared data)")
    p.add_argument(
        "--loop-seconds",
        type=float,
        metavar="S",
        help="how long the live 50 Hz loop runs for its jitter (default 10; 2 with --quick; 0 skips it)",
    )
    p.add_argument(
        "--filter",
        default="paper",
        choices=("paper", "one_euro", "zero_phase"),
        help="smoother of the delivered motion measured (default paper: the 6-sample moving average)",
    )
    p.add_argument("--quick", action="store_true", help="2 recordings, 150 frames each: well under a minute")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object on stdout")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from kinemimic.bench import BenchSettings, format_table
    from kinemimic.bench import run as bench_run
    from kinemimic.bench.baseline import require_mink
    from kinemimic.errors import ConfigError

    require_mink()
    s = BenchSettings.quick() if args.quick else BenchSettings()
    changes: dict[str, object] = {}
    if args.robot:
        changes.update(robots=tuple(args.robot), optional=())
    changes["filter"] = args.filter
    if args.files is not None:
        changes["files"] = args.files
    if args.frames is not None:
        if args.frames < 1:
            raise ConfigError(f"--frames {args.frames}: must be at least 1")
        changes["max_frames"] = args.frames
    if args.floor_frames is not None:
        if args.floor_frames < 1:
            raise ConfigError(f"--floor-frames {args.floor_frames}: must be at least 1")
        changes["floor_frames"] = args.floor_frames
    if args.data:
        changes["data_dir"] = Path(args.data)
    if args.loop_seconds is not None:
        if args.loop_seconds < 0:
            raise ConfigError(f"--loop-seconds {args.loop_seconds}: must be 0 or more")
        changes["loop_seconds"] = args.loop_seconds
    from dataclasses import replace

    s = replace(s, **changes)  # type: ignore[arg-type]

    def log(msg: str) -> None:
        print(msg, file=sys.stderr, flush=True)

    result = bench_run(s, log=None if args.json else log)
    if args.json:
        emit_json(result)
    else:
        print(format_table(result))
    return 0
