"""Falls and fidelity for several balance settings: each a JSON object of BalanceSettings fields, nested by group
(``'{"single": {"handover_s": 0.8}, "trust": null}'``).

Run: ``python benchmarks/sweep_balance.py '{}' '{"single": {"handover_s": 0.4}}' [--datasets ...] [--files ...]
[--seeds 0,1,2]
[--jobs 2]``. With several seeds (each a draw of the servos' backlash) a fall counts once per seed it happens in.
"""

from __future__ import annotations

import argparse
import json
import sys
from functools import partial
from multiprocessing import Pool

import numpy as np
from diagnose_falls import _items, diagnose


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("configs", nargs="+", help="JSON objects of BalanceSettings fields")
    ap.add_argument("--datasets", default="msrc12,utkinect-seg,msr-action3d")
    ap.add_argument("--files", default="")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--seeds", default="0", help="backlash draws, comma-separated")
    ap.add_argument("--verbose", action="store_true", help="list the falls")
    args = ap.parse_args(argv)
    items = _items(args.datasets.split(","), [x for x in args.files.split(",") if x], 0)
    seeds = [int(x) for x in args.seeds.split(",")]
    with Pool(args.jobs) as pool:
        for cfg in args.configs:
            kw = json.loads(cfg)
            rows = [
                dict(r, seed=sd)
                for sd in seeds
                for rs in pool.imap(partial(diagnose, balance_kw=kw, seed=sd), items)
                for r in rs
            ]
            parts = []
            for ds in args.datasets.split(","):
                r = [x for x in rows if x["dataset"] == ds]
                parts.append(f"{ds} {sum(x['fell'] for x in r)}/{len(r)} fid {np.mean([x['fid'] for x in r]):.2f}")
            print(cfg, " | ".join(parts), flush=True)
            if args.verbose:
                print("   ", " ".join(f"{x['file'][:14]}:{x['label']}:{x['seed']}" for x in rows if x["fell"]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
