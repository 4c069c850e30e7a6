"""Export speed of ROS 2 bags: real recordings retargeted, then written as MCAP bags (``kinemimic.ros2``).

Run: ``python benchmarks/bench_bag.py [--robot mbot] [--files F.csv ...] [--repeat 2]``.

For each MSRC-12 recording (default three), the motion (with its source skeleton, so every topic is written)
is written as one ``.mcap`` ``--repeat`` times to a temporary folder; prints frames, messages, bytes, and
frames per second of wall time and of this process's CPU time (the best of the repeats; on a shared machine
the CPU figure is the steadier one), and the totals.
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    from kinemimic.pipeline import Pipeline
    from kinemimic.robot import RobotModel
    from kinemimic.ros2 import write_bag
    from kinemimic.shared import shared_dir
    from kinemimic.sources import load

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default="mbot")
    ap.add_argument("--files", nargs="+", default=["P1_2_3_p08.csv", "P3_2_6A_p11.csv", "P2_1_1A_p12.csv"])
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args(argv)
    shared = shared_dir()
    if shared is None:
        raise SystemExit("needs the shared data folder (KINEMIMIC_SHARED)")
    robot = RobotModel.load(args.robot)
    pipe = Pipeline(robot)
    frames = 0
    seconds = cpu_seconds = 0.0
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.files:
            seq = load(shared / "data" / "msrc12" / name)
            motion = pipe.run(seq).motion
            motion = dataclasses.replace(motion, skeleton=seq.positions, skeleton_state=seq.state)
            best = best_cpu = float("inf")
            for k in range(args.repeat):
                out = Path(tmp) / f"{Path(name).stem}_{k}.mcap"
                c0, p0 = time.perf_counter(), time.process_time()
                info = write_bag(motion, robot, out)
                best = min(best, time.perf_counter() - c0)
                best_cpu = min(best_cpu, time.process_time() - p0)
            frames += len(motion)
            seconds += best
            cpu_seconds += best_cpu
            print(
                f"{name}: {len(motion)} frames, {sum(info['messages'].values())} messages, "
                f"{out.stat().st_size / 1e6:.1f} MB, {best:.2f} s ({best_cpu:.2f} s CPU): "
                f"{len(motion) / best:.0f} frames/s ({len(motion) / best_cpu:.0f} per CPU second)"
            )
    print(
        f"total: {frames} frames in {seconds:.2f} s ({cpu_seconds:.2f} s CPU): {frames / seconds:.0f} frames/s "
        f"({frames / cpu_seconds:.0f} per CPU second), {args.robot}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
