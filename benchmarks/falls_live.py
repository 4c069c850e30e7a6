"""Falls live: every recording imitated as the runtime does it, one pipeline step per 50 Hz tick on the skeleton
interpolated between its two newest frames, straight into MuJoCo physics (``simulate_closed_loop``), with the
simulated IMU fed back or not.

Run: ``python benchmarks/falls_live.py [--datasets msrc12,utkinect] [--seeds 0] [--imu '[null, {}]']
[--jobs 2]``. ``--imu`` lists IMU settings, one row each: ``null`` for no IMU feedback, or the fields of
``kinemimic.balance.imu.ImuSettings`` to change (``{}``: the defaults). A recording ends at its first fall.
"""

from __future__ import annotations

import argparse
import json
import sys
from multiprocessing import Pool
from pathlib import Path


def one(job: tuple[str, str, dict | None, int]) -> tuple[str, str, bool, float | None]:
    """One recording ``(dataset, path, IMU settings or None, seed)`` live: (dataset, file, fell, fall time)."""
    from kinemimic.pipeline import Pipeline
    from kinemimic.robot import RobotModel
    from kinemimic.sim.closed_loop import ImuSettings, simulate_closed_loop
    from kinemimic.sources import load

    ds, path, kw, seed = job
    robot = RobotModel.load("mbot")
    imu = ImuSettings(enabled=False) if kw is None else ImuSettings(**kw)
    rep = simulate_closed_loop(load(path), Pipeline(robot), seed=seed, imu=imu)
    return ds, Path(path).name, rep.fell, rep.fall_time_s


def main(argv: list[str] | None = None) -> int:
    from kinemimic.shared import recordings_of

    ap = argparse.ArgumentParser()
    ap.add_argument("--datasets", default="msrc12,utkinect")
    ap.add_argument("--seeds", default="0", help="backlash draws, comma-separated")
    ap.add_argument("--imu", default="[null, {}]", help="JSON list of IMU settings; null: no IMU, {}: the defaults")
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args(argv)
    datasets = args.datasets.split(",")
    seeds = [int(x) for x in args.seeds.split(",")]
    from kinemimic.balance.imu import ImuSettings
    from kinemimic.errors import ConfigError

    try:
        imus = json.loads(args.imu)
        for kw in imus:
            if kw is not None:
                ImuSettings(**kw)
    except (ValueError, TypeError, ConfigError) as e:
        print(f"falls_live: --imu: {e}", file=sys.stderr)
        return 2
    try:
        found = recordings_of(datasets)
    except LookupError as e:
        print(f"falls_live: --datasets: {e}", file=sys.stderr)
        return 2
    files = [(ds, str(p)) for ds, paths in found.items() for p in paths]
    with Pool(args.jobs) as pool:
        for kw in imus:
            rows = pool.map(one, [(ds, p, kw, sd) for sd in seeds for ds, p in files])
            parts = [f"{ds} {sum(r[2] for r in rows if r[0] == ds)}/{sum(r[0] == ds for r in rows)}" for ds in datasets]
            label = "no IMU" if kw is None else f"IMU {json.dumps(kw)}"
            print(f"{label}: " + " | ".join(parts), flush=True)
            print("    fell:", " ".join(f"{r[1]}@{r[3]:.1f}s" for r in rows if r[2]), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
