"""End to end on the real clock: ``kinemimic run`` into ``kinemimic virtual-robot`` through a pty, as JSON.

Run: ``python benchmarks/bench_e2e.py [--seconds 60] [--source SPEC] [--protocol native] [--skeleton hold]
[--rt-priority N] [--json OUT]``.

Two processes, as in use: the virtual robot makes a pseudo-terminal pair and steps the MuJoCo robot at 50 Hz
with the frames it decodes; ``kinemimic run`` replays a recording (by default an MSRC-12 file from the shared
data, looped, at its own 30 Hz) through the whole pipeline and writes serial frames into the pty. Reported:
the loop's tick jitter, missed ticks and compute time, the latency from a skeleton's arrival to its frame's
bytes being written (p50/p99; it includes the wait for the next 50 Hz tick, up to 20 ms, as the paper's loop
does), the serial sink's own part of it (tick to bytes written), and what the robot received (frames, CRC
errors, frames missing by sequence number, whether it fell). The goal: jitter p99 <= 2 ms, no missed ticks,
latency p99 <= one period plus 5 ms (25 ms), tick to bytes p99 <= 5 ms.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

GOAL_JITTER_P99_MS = 2.0
GOAL_LATENCY_P99_MS = 25.0
GOAL_TICK_TO_WRITE_P99_MS = 5.0


def _default_source() -> str:
    from kinemimic.shared import shared_dir

    root = shared_dir()
    path = root / "data" / "msrc12" / "P2_1_1A_p12.csv" if root is not None else None
    if path is None or not path.is_file():
        raise SystemExit("bench_e2e: no shared data (set KINEMIMIC_SHARED) and no --source given")
    return f"file:{path}?loop=1"


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "kinemimic.cli", *args]


def _wait_for(path: Path, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if path.exists():
            return True
        time.sleep(0.02)
    return path.exists()


def measure(
    seconds: float,
    source: str,
    protocol: str = "native",
    skeleton: str = "hold",
    rt_priority: int | None = None,
) -> dict[str, Any]:
    """Run the two processes for ``seconds`` s of imitation; the figures as a dict."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    with tempfile.TemporaryDirectory(prefix="kinemimic-bench-e2e-") as tmp:
        d = Path(tmp)
        port_file, stats_file = d / "port", d / "stats.json"
        vr = subprocess.Popen(
            _cli(
                "virtual-robot",
                "--port",
                "pty",
                "--protocol",
                protocol,
                "--port-file",
                str(port_file),
                "--grace",
                "2",
                "--json",
            ),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )
        run = None
        try:
            if not _wait_for(port_file, 60.0):
                raise SystemExit("bench_e2e: the virtual robot did not start")
            port = port_file.read_text(encoding="utf-8").strip()
            cmd = [
                "run",
                "--source",
                source,
                "--sink",
                f"serial:{port}?protocol={protocol}",
                "--duration",
                str(seconds),
                "--operator",
                "first",
                "--skeleton",
                skeleton,
                "--stats-json",
                str(stats_file),
                "--json",
            ]
            if rt_priority is not None:
                cmd += ["--rt-priority", str(rt_priority)]
            load_before = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
            t0 = time.perf_counter()
            run = subprocess.Popen(_cli(*cmd), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
            run_out, run_err = run.communicate(timeout=seconds + 120)
            wall = time.perf_counter() - t0
            if run.returncode != 0:
                raise SystemExit(f"bench_e2e: kinemimic run failed: {run_err.strip()}")
            vr_out, vr_err = vr.communicate(timeout=30)
            if vr.returncode != 0:
                raise SystemExit(f"bench_e2e: the virtual robot failed: {vr_err.strip()}")
        finally:
            for p in (run, vr):
                if p is not None and p.poll() is None:
                    p.kill()
                    p.wait()
        st = json.loads(stats_file.read_text(encoding="utf-8"))
        robot = json.loads(vr_out)
    serial = next((s for s in st["sinks"] if s.get("sink") == "serial"), {})
    rt = st["runtime"]
    jitter_p99 = st["jitter_ms"]["p99"] or 0.0
    latency_p99 = st["latency_ms"]["p99"]
    tick_to_write = (serial.get("tick_to_write_ms") or {}).get("p99")
    return {
        "seconds": seconds,
        "wall_s": round(wall, 3),
        "source": source,
        "protocol": protocol,
        "skeleton": skeleton,
        "ticks": st["ticks"],
        "missed_ticks": st["missed_ticks"],
        "jitter_ms": st["jitter_ms"],
        "compute_ms": st["compute_ms"],
        "latency_ms": st["latency_ms"],
        "tick_to_write_ms": serial.get("tick_to_write_ms"),
        "operator_frames": st["operator_frames"],
        "serial": {
            k: serial.get(k)
            for k in (
                "frames_written",
                "frames_dropped",
                "skipped_while_disconnected",
                "reconnects",
                "write_errors",
            )
        },
        "robot": {
            k: robot.get(k)
            for k in (
                "frames",
                "crc_errors",
                "bad_frames",
                "frames_missing",
                "fell",
                "max_tilt_deg",
                "reason",
            )
        },
        "realtime_priority": rt_priority if rt.get("realtime") else None,
        "load_average_before": load_before,
        "load_average_after": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
        "cpus": os.cpu_count(),
        "goal": {
            "jitter_p99_ms_max": GOAL_JITTER_P99_MS,
            "missed_ticks": 0,
            "latency_p99_ms_max": GOAL_LATENCY_P99_MS,
            "tick_to_write_p99_ms_max": GOAL_TICK_TO_WRITE_P99_MS,
        },
        "goal_met": bool(
            st["missed_ticks"] == 0
            and jitter_p99 <= GOAL_JITTER_P99_MS
            and latency_p99 is not None
            and latency_p99 <= GOAL_LATENCY_P99_MS
            and (tick_to_write or 0.0) <= GOAL_TICK_TO_WRITE_P99_MS
        ),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="how long the run imitates (s, default 60)")
    ap.add_argument("--source", help="a source spec (default: a looping MSRC-12 recording)")
    ap.add_argument("--protocol", default="native", help="wire format (default native)")
    ap.add_argument("--skeleton", choices=("hold", "interpolate"), default="hold")
    ap.add_argument(
        "--rt-priority",
        type=int,
        default=None,
        help="run the loop thread at this SCHED_FIFO priority (1-99; needs root or CAP_SYS_NICE)",
    )
    ap.add_argument("--json", help="also write the result to this file")
    args = ap.parse_args(argv)
    if not args.seconds > 0:
        ap.error("--seconds must be > 0")
    out = measure(args.seconds, args.source or _default_source(), args.protocol, args.skeleton, args.rt_priority)
    from kinemimic.atomic import write_json

    print(json.dumps(out, indent=2))
    if args.json:
        write_json(args.json, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
