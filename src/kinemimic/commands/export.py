"""``kinemimic export MOTION.npz -o OUT.mcap``: a motion file as a ROS 2 bag (or CSV)."""

from __future__ import annotations

import argparse
from pathlib import Path

from kinemimic.commands._common import emit_json
from kinemimic.errors import ConfigError


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "export",
        help="a motion file as a ROS 2 bag (MCAP) for Foxglove, RViz2 and ros2 bag play",
        description="Write a motion as a rosbag2 bag: OUT.mcap (one MCAP file) or OUT (a rosbag2 folder with "
        "metadata.yaml), with /joint_states, /tf, /tf_static, /robot_description, /kinemimic/skeleton "
        "(when the motion keeps its skeleton) and /kinemimic/balance/*; OUT.csv writes CSV (degrees).",
    )
    p.add_argument("motion", help="motion file (.npz)")
    p.add_argument("-o", "--output", required=True, help="OUT.mcap, a folder name without an extension, or OUT.csv")
    p.add_argument("--robot", help="a shipped robot or a profile.toml path (default: the motion's robot)")
    p.add_argument("--mjcf", help="the robot's MJCF, instead of the one its profile names")
    p.add_argument("--start", type=float, default=0.0, metavar="SEC",
                   help="time of the first frame in the bag, s (default 0: the motion's own times)")  # fmt: skip
    p.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from kinemimic.motion import Motion
    from kinemimic.robot import RobotModel

    motion = Motion.load(args.motion)
    out = Path(args.output)
    if out.suffix.lower() == ".csv":
        motion.to_csv(out)
        summary = {"output": str(out), "frames": len(motion)}
    else:
        from kinemimic.ros2 import is_bag_path, write_bag

        if not is_bag_path(out):
            raise ConfigError(f"-o {args.output}: write OUT.mcap, a folder name without an extension, or OUT.csv")
        robot = RobotModel.load(args.robot or motion.robot, mjcf=args.mjcf)
        if motion.joint_names != robot.joint_names:
            raise ConfigError(f"--robot {args.robot or motion.robot}: {args.motion} holds joints of {motion.robot!r}")
        summary = write_bag(motion, robot, out, start_s=args.start)
        summary["frames_per_s"] = round(len(motion) / max(summary["seconds"], 1e-9), 1)
    if args.json:
        emit_json(summary)
    else:
        extra = f" ({summary['frames_per_s']:.0f} frames/s)" if "frames_per_s" in summary else ""
        print(f"{args.motion}: {summary['frames']} frames -> {out}{extra}")
    return 0
