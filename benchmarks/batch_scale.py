"""Batch scale: ``kinemimic batch --simulate`` over shared recordings, both robots, with 1 and 2 workers.

Run: ``python benchmarks/batch_scale.py [--per-dataset N] [--datasets a,b] [--workers 1,2] [--robots mbot,op3]
[--json OUT]``.
Each run starts from an empty output folder on a fresh local Dask cluster (processes, one thread each), whose
workers first run one job per robot outside the timing (imports, compiled kernels, robot models). The
recordings: all of them with ``--per-dataset 0``, else the N shortest of each shared dataset (by file size).

Reported per run: wall time (cluster start included, and without it), the sum of the jobs' own work
seconds, the overhead of the batch over that sum divided by the workers, the speed-up of N workers over
one, and the share of the workers' time they had a core (the CPU seconds of the jobs over workers x batch
wall time: below 1 when other processes take the cores); per dataset the mean seconds of retargeting and of
physics per job and per second of recording; the falls and fidelity table per dataset and robot.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

DATASETS = ("msrc12", "utkinect", "msr-action3d", "bvh", "ntu-rgbd", "nw-ucla")


def recordings(shared: Path, per_dataset: int, datasets: tuple[str, ...] = DATASETS) -> list[str]:
    from kinemimic.batch.jobs import discover

    out = []
    for ds in datasets:
        d = shared / "data" / ds
        if not d.is_dir():
            continue
        files = [p for p, _ in discover([str(d)])]
        files.sort(key=lambda p: (p.stat().st_size, p.name))
        out += [str(p) for p in (files if per_dataset <= 0 else files[:per_dataset])]
    return out


def _warm(path: str, robots: list[str]) -> int:
    """On a worker: one job per robot outside the timed run (imports, compiled kernels, robot models);
    returns the process's resident memory (bytes)."""
    import tempfile as tf

    import psutil

    from kinemimic.batch.task import _robot, _settings
    from kinemimic.batch.work import retarget_file, simulate_file

    with tf.TemporaryDirectory() as d:
        for r in robots:
            robot = _robot(r, None)
            opts = {"window": 6, "leg_window": 18, "trunk_window": 30, "no_balance": False, "calibration": None}
            res = retarget_file(path, Path(d) / "m.npz", robot, _settings(opts, "show"))
            simulate_file(res.result.motion, robot, count_self_collisions=True)
    return int(psutil.Process().memory_info().rss)


def _rss() -> int:
    import psutil

    return int(psutil.Process().memory_info().rss)


def one_run(files: list[str], robots: list[str], workers: int) -> dict:
    from distributed import Client, LocalCluster

    from kinemimic.batch.runner import run_batch

    options = {"window": 6, "leg_window": 18, "trunk_window": 30, "no_balance": False, "calibration": None,
               "mjcf": None, "body": None, "simulate": True, "seed": 0}  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                               dashboard_address=":0", silence_logs=40)  # fmt: skip
        client = Client(cluster)
        client.wait_for_workers(workers)
        t_start = time.perf_counter() - t0
        tw = time.perf_counter()
        smallest = min(files, key=lambda f: Path(f).stat().st_size)
        client.run(_warm, smallest, robots)
        t_warm = time.perf_counter() - tw
        try:
            res = run_batch(files, tmp, robots, ["show"], options, scheduler=cluster.scheduler_address)
            rss = max(client.run(_rss).values())
        finally:
            client.close()
            cluster.close()
        wall = time.perf_counter() - t0
    rows = res.rows
    work = float(sum(r["work_s"] or 0 for r in rows))
    cpu = float(sum(r["cpu_s"] or 0 for r in rows))
    per_ds: dict[str, dict] = {}
    for ds in sorted({r["dataset"] for r in rows}):
        g = [r for r in rows if r["dataset"] == ds and r["status"] == "ok"]
        dur = sum(r["duration_s"] for r in g)
        per_ds[ds] = {
            "jobs": len(g),
            "recording_s": round(dur, 1),
            "retarget_s_mean": round(float(np.mean([r["retarget_s"] for r in g])), 3),
            "physics_s_mean": round(float(np.mean([r["sim_s"] for r in g])), 3),
            "retarget_s_per_recording_s": round(sum(r["retarget_s"] for r in g) / dur, 4),
            "physics_s_per_recording_s": round(sum(r["sim_s"] for r in g) / dur, 4),
        }
    from kinemimic.batch.report import summary_table

    return {
        "workers": workers,
        "jobs": len(rows),
        "failed": res.failed,
        "wall_s": round(wall, 2),
        "cluster_start_s": round(t_start, 2),
        "worker_warmup_s": round(t_warm, 2),
        "worker_rss_mb": round(rss / 2**20, 1),
        "batch_s": round(res.wall_s, 2),
        "work_s_sum": round(work, 2),
        "cpu_s_sum": round(cpu, 2),
        "cpu_share": round(cpu / (workers * res.wall_s), 3),
        "overhead": round(res.wall_s / (work / workers) - 1, 3),
        "per_dataset_cost": per_ds,
        "table": summary_table(rows),
        "errors": [r["error"] for r in rows if r["status"] != "ok"],
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--per-dataset", type=int, default=4, help="the N shortest recordings of each dataset (0: all)")
    ap.add_argument("--datasets", default=",".join(DATASETS), help="comma-separated shared dataset folders")
    ap.add_argument("--workers", default="1,2")
    ap.add_argument("--robots", default="mbot,op3")
    ap.add_argument("--json", metavar="OUT")
    a = ap.parse_args()
    from kinemimic.shared import shared_dir

    shared = shared_dir()
    if shared is None:
        print("shared data folder not found", file=sys.stderr)
        return 2
    files = recordings(shared, a.per_dataset, tuple(a.datasets.split(",")))
    robots = a.robots.split(",")
    print(f"{len(files)} recordings x {len(robots)} robots, --simulate", file=sys.stderr)
    runs = []
    for w in (int(x) for x in a.workers.split(",")):
        r = one_run(files, robots, w)
        runs.append(r)
        print(
            f"{w} worker(s): {r['batch_s']:.1f} s batch ({r['wall_s']:.1f} s with cluster start), "
            f"work {r['work_s_sum']:.1f} s, overhead {100 * r['overhead']:.1f}%",
            file=sys.stderr,
        )
    if len(runs) > 1:
        base = runs[0]["batch_s"] * runs[0]["workers"]
        for r in runs[1:]:
            r["speedup_vs_first"] = round(base / runs[0]["workers"] / r["batch_s"], 3)
    out = {"recordings": len(files), "robots": robots, "runs": runs}
    text = json.dumps(out, indent=1)
    if a.json:
        Path(a.json).write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
