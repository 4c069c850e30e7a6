"""``kinemimic calibrate``: the foot offsets that let the robot stand upright in its initial pose."""

from __future__ import annotations

import argparse

import numpy as np

from kinemimic.commands._common import add_robot, emit_json, load_robot
from kinemimic.errors import ConfigError


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "calibrate",
        help="calibration offsets: found on the simulated robot, or entered for a real one",
        description="Find the ankle offsets that make the simulated robot stand upright in its "
        "initial pose (paper 6.1), or write offsets measured on a real robot "
        "(--set JOINT=DEG ...).",
    )
    p.add_argument("-o", "--output", default="calibration.toml", help="calibration file to write")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="JOINT=DEG",
        help="an offset measured on the real robot, in degrees (repeatable); skips the simulation",
    )
    p.add_argument("--seed", type=int, default=0, help="backlash draw of the simulated robot")
    p.add_argument("--json", action="store_true")
    add_robot(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from kinemimic.calibration import Calibration

    robot = load_robot(args)
    if args.set:
        offsets = {}
        for item in args.set:
            name, _, value = item.partition("=")
            if name not in robot.joint_names:
                raise ConfigError(f"--set {item}: {robot.name} has no joint {name!r}")
            try:
                offsets[name] = float(value)
            except ValueError:
                raise ConfigError(f"--set {item}: the offset must be a number of degrees") from None
        cal = Calibration.from_degrees(offsets, robot=robot.name)
        summary = {"output": args.output, "robot": robot.name, "offsets_deg": offsets, "source": "entered"}
    else:
        from kinemimic.sim.calibrate import find_foot_offsets

        res = find_foot_offsets(robot, seed=args.seed)
        cal = Calibration(res.offsets_rad, robot=robot.name)
        summary = {
            "output": args.output,
            "robot": robot.name,
            "source": "simulation",
            "seed": args.seed,
            "offsets_deg": {k: round(float(np.degrees(v)), 3) for k, v in res.offsets_rad.items()},
            "tilt_before_deg": round(float(np.degrees(res.tilt_before_rad)), 3),
            "tilt_after_deg": round(float(np.degrees(res.tilt_after_rad)), 3),
            "rounds": res.rounds,
        }
    cal.save(args.output)
    if args.json:
        emit_json(summary)
    else:
        print(f"calibration for {robot.name} -> {args.output}")
        for k, v in summary["offsets_deg"].items():
            print(f"  {k:16s} {v:+.2f} deg")
        if "tilt_before_deg" in summary:
            print(f"  torso tilt {summary['tilt_before_deg']:.2f} deg -> {summary['tilt_after_deg']:.2f} deg")
    return 0
