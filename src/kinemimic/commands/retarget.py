"""``kinemimic retarget INPUT``: a recording to a motion file."""

from __future__ import annotations

import argparse
from pathlib import Path

from kinemimic.commands._common import add_filter, add_pipeline, add_robot, emit_json, load_robot, pipeline_settings


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "retarget",
        help="a recording to a motion file (.npz, or .csv)",
        description="Retarget a Kinect-style recording onto the robot and write a motion file.",
    )
    p.add_argument(
        "input",
        help="recording: MSRC-12 .csv, UTKinect joints_*.txt, MSR Action3D, BVH, NTU RGB+D .skeleton, N-UCLA .json, "
        "or a video (.mp4 .avi .webm .mov)",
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
    p.add_argument(
        "--body", metavar="ID|INDEX", help="which body of a multi-body recording (NTU RGB+D; default: operator rule)"
    )
    add_filter(p)
    add_robot(p)
    add_pipeline(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from kinemimic.batch.work import retarget_file

    settings = pipeline_settings(args)
    robot = load_robot(args)
    out = Path(args.output) if args.output else Path(args.input).with_suffix(".npz")
    outcome = retarget_file(args.input, out, robot, settings, args.format, args.body, args.csv, args.keep_skeleton)
    res = outcome.result
    summary = outcome.summary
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
        sm, lag = summary["smoothness"], summary["lag_ms"]
        print(
            f"  filter {summary['filter']}: "
            + "; ".join(
                f"{g} RMS acceleration {sm[g]['acc_rms_deg_s2']:.0f} deg/s^2, lag {lag[g]['xcorr']} ms"
                for g in ("arms", "legs")
                if g in sm
            )
        )
        if "video" in summary:
            v = summary["video"]
            print(
                f"  pose model: {v['frames']} frames at {v['pose_fps']} frames/s ({v['pose_ms']['p50']} ms each); "
                f"operator for {v['operator']['seconds']} s, ids {v['operator']['ids']}"
            )
    return 0
