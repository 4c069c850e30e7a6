"""The retargeting benchmark: ``kinemimic bench`` over all the shared MSRC-12 recordings, written to a file.

Run: ``python benchmarks/bench_retarget.py [--json OUT] [--robot R ...] [--files N] [--floor-frames N]
[--quick]``. Prints the table on stdout and, with ``--json``, writes the full result (every robot's timings,
fidelity per segment, goals, the machine) to OUT. The same as ``kinemimic bench``; it exists so the figures of
docs/benchmarks.md come from one command that keeps its output.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace


def main(argv: list[str] | None = None) -> int:
    from kinemimic.bench import BenchSettings, format_table, run

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", metavar="OUT", help="write the result here")
    ap.add_argument("--robot", action="extend", nargs="+", metavar="R")
    ap.add_argument("--files", type=int)
    ap.add_argument("--floor-frames", type=int)
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    s = BenchSettings.quick() if args.quick else BenchSettings()
    if args.robot:
        s = replace(s, robots=tuple(args.robot), optional=())
    if args.files is not None:
        s = replace(s, files=args.files)
    if args.floor_frames is not None:
        s = replace(s, floor_frames=args.floor_frames)
    result = run(s, log=lambda m: print(m, file=sys.stderr, flush=True))
    print(format_table(result))
    if args.json:
        from kinemimic.atomic import write_json

        write_json(args.json, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
