"""``kinemimic demo``: the built-in choreography through the whole pipeline and the physics simulation."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from kinemimic.atomic import atomic_path
from kinemimic.commands._common import add_robot, emit_json, load_robot


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("demo", help="the built-in choreography through the pipeline and physics, with a report")
    p.add_argument("--out", default="kinemimic-demo", help="report folder (default ./kinemimic-demo)")
    p.add_argument("--mode", default="show", choices=("show", "mirror"))
    p.add_argument("--no-render", action="store_true", help="skip the rendered pictures")
    p.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    add_robot(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from kinemimic.bench.metrics import fidelity
    from kinemimic.pipeline import Pipeline, PipelineSettings
    from kinemimic.sim import simulate_motion
    from kinemimic.sim.report import plot_balance, plot_trajectories, skeleton_beside_robot
    from kinemimic.sources.choreography import choreography, demo_people

    t_start = time.perf_counter()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    robot = load_robot(args)
    label, body = demo_people()[1]
    seq = choreography(body=body)
    settings = PipelineSettings().with_mode(args.mode)
    res = Pipeline(robot, settings).run(seq)
    motion = res.motion
    motion_path = motion.save(out / "motion.npz")
    fid = fidelity(robot, res.positions_used, motion.q, args.mode).summary()
    rep = simulate_motion(motion, robot, seed=0)
    sim = rep.summary()
    marks = [(float(t), str(n)) for t, n in seq.source.get("marks", [])]
    files = [str(motion_path)]
    files.append(str(plot_trajectories(motion, out / "joints.png", marks)))
    files.append(
        str(
            plot_balance(
                motion.t,
                res.balance.margin_m,
                motion.stability,
                res.balance.support,
                rep.t,
                rep.com_margin_m,
                out / "balance.png",
            )
        )
    )
    if not args.no_render:
        idx = [int(np.argmin(np.abs(seq.t - (t + 1.3)))) for t, _ in marks]
        files.append(
            str(
                skeleton_beside_robot(
                    res.positions_used[idx],
                    motion.q[idx],
                    seq.t[idx],
                    robot,
                    out / "poses.png",
                    [n for _, n in marks],
                )
            )
        )
    summary = {
        "robot": robot.name,
        "mode": args.mode,
        "performer_height_m": round(body.height_m, 2),
        "frames": len(motion),
        "duration_s": round(motion.duration_s, 2),
        "fidelity_deg": fid,
        "ms_per_frame": round(res.ms_per_frame, 4),
        "limit_hits": res.limit_hits,
        "stability": sim["stability"],
        "simulation": sim,
        "files": files,
        "elapsed_s": round(time.perf_counter() - t_start, 1),
    }
    with atomic_path(out / "summary.json") as tmp:
        tmp.write_text(json.dumps(summary, indent=2, default=float))
    if args.json:
        emit_json(summary)
    else:
        print(
            f"kinemimic demo: {len(marks)} moves, {summary['duration_s']} s, performer {body.height_m:.2f} m, "
            f"robot {robot.name}, mode {args.mode}"
        )
        print(
            f"  retargeting: {res.ms_per_frame:.3f} ms/frame; fidelity {fid['mean']:.1f} deg mean, "
            f"{fid['p95']:.1f} deg p95"
        )
        state = f"FELL at {sim['fall_time_s']:.1f} s" if sim["fell"] else "stayed on its feet"
        margin_p5_mm = 1000 * (sim["com_margin_m"]["p5"] or 0)
        print(f"  physics: {state}; COM margin p5 {margin_p5_mm:.1f} mm")
        print(f"  report in {out}/: " + ", ".join(Path(f).name for f in files))
    return 0
