"""``kinemimic import BAG -o OUT.npz --robot R``: a ROS 2 JointState stream as a motion file."""

from __future__ import annotations

import argparse
from pathlib import Path

from kinemimic.commands._common import emit_json
from kinemimic.errors import ConfigError


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "import",
        help="a ROS 2 bag's sensor_msgs/JointState stream as a motion file",
        description="Read the JointState messages of a rosbag2 bag (an .mcap file or a bag folder) into a "
        "motion of a robot whose profile names those joints; check it with `simulate`, play it with `play`.",
    )
    p.add_argument("bag", help="the bag: FILE.mcap or a rosbag2 folder")
    p.add_argument("-o", "--output", required=True, metavar="OUT.npz", help="the motion file to write")
    p.add_argument("--robot", required=True, help="a shipped robot or a profile.toml path")
    p.add_argument("--mjcf", help="the robot's MJCF, instead of the one its profile names")
    p.add_argument("--topic", default="/joint_states", help="the JointState topic (default /joint_states)")
    p.add_argument("--mode", default="show", choices=("show", "mirror"), help="the motion's mode label")
    p.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from kinemimic.robot import RobotModel
    from kinemimic.ros2 import read_motion

    out = Path(args.output)
    if out.suffix.lower() != ".npz":
        raise ConfigError(f"-o {args.output}: the motion file must end in .npz")
    robot = RobotModel.load(args.robot, mjcf=args.mjcf)
    motion = read_motion(args.bag, robot, args.topic, mode=args.mode)
    motion.save(out)
    summary = {
        "output": str(out),
        "frames": len(motion),
        "duration_s": round(motion.duration_s, 3),
        "fps": round(motion.fps, 3),
        "robot": robot.name,
    }
    if args.json:
        emit_json(summary)
    else:
        print(f"{args.bag}: {len(motion)} frames ({motion.duration_s:.2f} s at {motion.fps:.3g} Hz) -> {out}")
    return 0
