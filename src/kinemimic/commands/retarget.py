"""``kinemimic retarget INPUT``: a recording to a motion file."""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import numpy as np

from kinemimic.bench.metrics import fidelity
from kinemimic.commands._common import add_pipeline, add_robot, emit_json, load_robot, pipeline_settings
from kinemimic.pipeline import Pipeline


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "retarget",
        help="a recording to a motion file (.npz, or .csv)",
        description="Retarget a Kinect-style recording onto the robot and write a motion file.",
    )
    p.add_argument(
        "input",
        help="recording: MSRC-12 .csv, UTKinect joints_*.txt, MSR Action3D, BVH, or a video (.mp4 .avi .webm .mov)",
    )
    p.add_argument(
        "-o",
        "--output",
        help="motion file to write (.npz; .csv exports CSV; .mcap or a name without an extension a ROS 2 bag) "
        "(default: INPUT.npz)",
    )
    p.add_argument(
        "--keep-skeleton", action="store_true", help="keep the source skeleton in the motion file (bags always do)"
    )
    p.add_argument("--format", help="input format (default: detected from the content)")
    p.add_argument("--csv", metavar="FILE", help="also export the motion as CSV (degrees)")
    p.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    add_robot(p)
    add_pipeline(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from kinemimic.sources import load

    settings = pipeline_settings(args)
    robot = load_robot(args)
    seq = load(args.input, args.format)
    pipe = Pipeline(robot, settings)
    res = pipe.run(seq)
    fid = fidelity(robot, res.positions_used, res.motion.q, settings.mode, mask=res.tracked)
    out = Path(args.output) if args.output else Path(args.input).with_suffix(".npz")
    motion = res.motion
    bag = out.suffix.lower() == ".mcap" or out.suffix == ""
    if args.keep_skeleton or bag:
        motion = replace(motion, skeleton=seq.positions, skeleton_state=seq.state)
    if out.suffix.lower() == ".csv":
        res.motion.to_csv(out)
    elif bag:
        from kinemimic.ros2 import write_bag

        write_bag(motion, robot, out)
    else:
        motion.save(out)
    if args.csv:
        res.motion.to_csv(args.csv)
    summary = {
        "output": str(out),
        "frames": len(res.motion),
        "fps": round(res.motion.fps, 3),
        "robot": robot.name,
        "mode": settings.mode,
        "balance": settings.balance.enabled,
        "joint_names": list(robot.joint_names),
        "fidelity_deg": fid.summary(),
        "limit_hits": res.limit_hits,
        "outliers_rejected": res.outliers_rejected,
        "ms_per_frame": round(res.ms_per_frame, 4),
        "stability": {
            n: int(np.sum(res.motion.stability == i)) for i, n in enumerate(("stable", "limit", "corrected"))
        },
    }
    if seq.source.get("format") == "video":  # through the pose model: its speed and the operator
        summary["video"] = {k: seq.source[k] for k in ("frames", "pose_fps", "pose_ms", "people", "operator")}
    if args.json:
        emit_json(summary)
    else:
        f = summary["fidelity_deg"]
        print(f"{args.input}: {summary['frames']} frames at {summary['fps']} fps -> {out}")
        print(f"  robot {robot.name}, mode {settings.mode}, balance {'on' if settings.balance.enabled else 'off'}")
        print(
            f"  fidelity {f['mean']:.1f} deg mean, {f['p95']:.1f} deg p95; limit hits {res.limit_hits}; "
            f"outliers rejected {res.outliers_rejected}; {res.ms_per_frame:.3f} ms/frame"
        )
        if "video" in summary:
            v = summary["video"]
            print(
                f"  pose model: {v['frames']} frames at {v['pose_fps']} frames/s ({v['pose_ms']['p50']} ms each); "
                f"operator for {v['operator']['seconds']} s, ids {v['operator']['ids']}"
            )
    return 0
