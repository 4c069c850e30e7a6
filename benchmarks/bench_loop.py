"""The 50 Hz loop on the real clock: tick jitter, missed ticks and compute time, printed as JSON.

Run: ``python benchmarks/bench_loop.py [--seconds 60] [--pipeline auto|real|stand-in]
[--skeleton hold|interpolate] [--source SPEC] [--rt-priority N] [--json OUT]``.

The loop is the real :class:`kinemimic.runtime.Runtime` on :class:`MonotonicClock` with a :class:`NullSink`.
Skeletons come from a source thread, as in a live run: by default an MSRC-12 recording from the shared data
replayed in a loop at its own 30 Hz (a synthetic standing person when the shared folder is absent). The
per-tick work is the real :class:`kinemimic.pipeline.Pipeline` for the M-bot when it can be imported
(``--pipeline auto``), or a stand-in that spends 0.3 ms per fresh skeleton (``--pipeline stand-in``). The
goal: jitter p99 <= 2 ms and no missed ticks.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from types import SimpleNamespace
from typing import Any

import numpy as np

GOAL_JITTER_P99_MS = 2.0


class StandInPipeline:
    """Costs ``cost_s`` (0.3 ms) of busy work per fresh skeleton and commands the standing pose."""

    def __init__(self, n: int = 23, cost_s: float = 0.0003) -> None:
        self.robot = SimpleNamespace(n=n, standing_q=np.zeros(n), max_velocity_rad_s=np.full(n, 6.0))
        self.mode = "show"
        self.cost_s = cost_s
        self._q = np.zeros(n)

    def step(self, skeleton: Any) -> Any:
        from kinemimic.motion import JointCommand

        t_end = time.perf_counter() + self.cost_s
        while time.perf_counter() < t_end:
            pass
        return JointCommand(t=skeleton.t, q=self._q)

    def hold(self, t: float) -> Any:
        from kinemimic.motion import JointCommand

        return JointCommand(t=t, q=self._q, held=True)

    def reset(self) -> None:
        pass


def _pipeline(kind: str) -> tuple[Any, str]:
    if kind in ("auto", "real"):
        try:
            from kinemimic.pipeline import Pipeline
            from kinemimic.robot import RobotModel
        except ImportError:
            if kind == "real":
                raise
        else:
            return Pipeline(RobotModel.load("mbot")), "real (kinemimic.pipeline.Pipeline, mbot)"
    return StandInPipeline(), "stand-in (0.3 ms per fresh skeleton)"


def _source(spec: str | None) -> tuple[Any, str]:
    from kinemimic.shared import shared_dir
    from kinemimic.skeleton import N_JOINTS, TRACKED, SkeletonSequence
    from kinemimic.sources.live import FileSource, parse_source

    if spec:
        return parse_source(spec), spec
    root = shared_dir()
    path = root / "data" / "msrc12" / "P2_1_1A_p12.csv" if root is not None else None
    if path is not None and path.is_file():
        return parse_source(f"file:{path}?loop=1"), f"file:{path.name}?loop=1"
    n = 300
    p = np.zeros((n, N_JOINTS, 3))
    p[:, :, 1] = np.linspace(-0.9, 0.7, N_JOINTS)
    p[:, :, 2] = 2.5
    seq = SkeletonSequence(np.arange(n) / 30.0, p, np.full((n, N_JOINTS), TRACKED, np.int8), {"fps": 30.0})
    return FileSource(seq, loop=True), "synthetic standing person, 30 Hz, looped"


def main(argv: list[str] | None = None) -> int:
    from kinemimic.runtime import MonotonicClock, NullSink, OperatorSettings, Runtime, RuntimeSettings

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="how long the loop runs (s, default 60)")
    ap.add_argument("--pipeline", choices=("auto", "real", "stand-in"), default="auto")
    ap.add_argument("--skeleton", choices=("hold", "interpolate"), default="hold")
    ap.add_argument("--source", help="a source spec (default: a looping MSRC-12 recording)")
    ap.add_argument(
        "--rt-priority",
        type=int,
        default=None,
        help="run the loop thread at this SCHED_FIFO priority (1-99; needs root or CAP_SYS_NICE)",
    )
    ap.add_argument("--json", help="also write the result to this file")
    args = ap.parse_args(argv)

    pipeline, pipeline_name = _pipeline(args.pipeline)
    source, source_name = _source(args.source)
    clock = MonotonicClock()
    sink = NullSink(clock)
    settings = RuntimeSettings(
        skeleton=args.skeleton, operator=OperatorSettings(policy="first"), realtime_priority=args.rt_priority
    )
    rt = Runtime(pipeline, source, [sink], clock, settings)
    t0 = time.perf_counter()
    result = rt.run(duration_s=args.seconds)
    wall = time.perf_counter() - t0
    st = rt.stats()
    out = {
        "seconds": args.seconds,
        "wall_s": round(wall, 3),
        "pipeline": pipeline_name,
        "source": source_name,
        "skeleton": args.skeleton,
        "rate_hz": st["rate_hz"],
        "ticks": st["ticks"],
        "missed_ticks": st["missed_ticks"],
        "jitter_ms": st["jitter_ms"],
        "compute_ms": st["compute_ms"],
        "period_ms": st["period_ms"],
        "latency_ms": st["latency_ms"],
        "frames": st["frames"],
        "end_reason": result.reason,
        "realtime_priority": args.rt_priority if st["realtime"] else None,
        "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
        "cpus": os.cpu_count(),
        "goal": {"jitter_p99_ms_max": GOAL_JITTER_P99_MS, "missed_ticks": 0},
        "goal_met": bool(st["missed_ticks"] == 0 and (st["jitter_ms"]["p99"] or 0.0) <= GOAL_JITTER_P99_MS),
    }
    from kinemimic.atomic import write_json

    print(json.dumps(out, indent=2))
    if args.json:
        write_json(args.json, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
