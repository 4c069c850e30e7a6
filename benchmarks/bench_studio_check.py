"""The studio check's speed: :func:`kinemimic.editing.check` of a 60 s clip against real time.

Run: ``python benchmarks/bench_studio_check.py [--robot R ...] [--seconds S] [--repeat N] [--json OUT]``. The
clip is the built-in choreography (as ``kinemimic demo`` makes it) joined to itself with the editor's blend
and trimmed to ``--seconds`` (60); the check replays it in MuJoCo physics with the self-collision detector
on every tick. Prints one line per robot: wall time (best of ``--repeat``), the ratio to real time (goal
>= 10x), the process's CPU time and its ratio (what the wall time is on an idle core), the load average, the
marks found, and the kinematic self-collision scan's time.
"""

from __future__ import annotations

import argparse
import os
import platform
import time


def main(argv: list[str] | None = None) -> int:
    from kinemimic import editing
    from kinemimic.pipeline import Pipeline, PipelineSettings
    from kinemimic.robot import RobotModel
    from kinemimic.sim.self_collision import self_collisions_kinematic
    from kinemimic.sources.choreography import choreography, demo_people

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", action="append", metavar="R", help="robots (default mbot)")
    ap.add_argument("--seconds", type=float, default=60.0, help="clip length (s, default 60)")
    ap.add_argument("--repeat", type=int, default=3, help="runs per robot; the best is reported (default 3)")
    ap.add_argument("--json", metavar="OUT", help="write the results here")
    args = ap.parse_args(argv)
    results = []
    for name in args.robot or ["mbot"]:
        robot = RobotModel.load(name)
        base = Pipeline(robot, PipelineSettings()).run(choreography(body=demo_people()[1][1])).motion
        clip = base
        while clip.duration_s < args.seconds:
            clip = editing.concat(clip, base, 0.5)
        clip = editing.trim(clip, 0.0, args.seconds)
        walls, cpus = [], []
        report = None
        for _ in range(max(1, args.repeat)):
            t0, c0 = time.perf_counter(), time.process_time()
            report = editing.check(clip, robot)
            walls.append(time.perf_counter() - t0)
            cpus.append(time.process_time() - c0)
        assert report is not None
        t0 = time.perf_counter()
        self_collisions_kinematic(clip.q, clip.t, robot)
        kin = time.perf_counter() - t0
        wall = min(walls)
        simulated = clip.duration_s if not report.fell else float(report.summary["fall_time_s"] or 0.0)
        kinds: dict[str, int] = {}
        for m in report.marks:
            kinds[m.kind] = kinds.get(m.kind, 0) + 1
        row = {
            "robot": name,
            "clip_s": round(clip.duration_s, 2),
            "simulated_s": round(simulated, 2),
            "wall_s": [round(w, 3) for w in walls],
            "x_real_time": round(simulated / wall, 1),
            "cpu_s": [round(c, 3) for c in cpus],
            "x_real_time_cpu": round(simulated / min(cpus), 1),
            "load_average": [round(x, 2) for x in os.getloadavg()],
            "marks": kinds,
            "kinematic_self_collision_s": round(kin, 4),
        }
        results.append(row)
        print(
            f"{name}: check of a {clip.duration_s:.1f} s clip (simulated {simulated:.1f} s) in {wall:.2f} s "
            f"(best of {len(walls)}: {', '.join(f'{w:.2f}' for w in walls)}) = {simulated / wall:.1f}x real time "
            f"(goal >= 10x); CPU {min(cpus):.2f} s = {simulated / min(cpus):.1f}x; load average "
            f"{os.getloadavg()[0]:.1f}; marks {kinds}; kinematic self-collision scan {1e3 * kin:.0f} ms"
        )
    if args.json:
        from kinemimic.atomic import write_json

        write_json(
            args.json,
            {"results": results, "machine": {"cpus": os.cpu_count(), "platform": platform.platform()}},
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
