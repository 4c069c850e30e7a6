"""Replay a motion on the simulated robot (MuJoCo physics) and see whether it stands.

    python examples/02_check_in_physics.py [MOTION.npz] [--seed N]

Without a motion it retargets the built-in choreography first. The servos settle off their targets by a
backlash drawn from the seed, as real servos do.
"""

from __future__ import annotations

import argparse

from kinemimic.motion import Motion
from kinemimic.pipeline import Pipeline
from kinemimic.robot import RobotModel
from kinemimic.sim import simulate_motion
from kinemimic.sources.choreography import choreography, demo_people


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("motion", nargs="?", help="a motion file (.npz)")
    ap.add_argument("--seed", type=int, default=0, help="backlash draw")
    args = ap.parse_args(argv)

    robot = RobotModel.load("mbot")
    if args.motion:
        motion = Motion.load(args.motion)
    else:
        motion = Pipeline(robot).run(choreography(body=demo_people()[0][1])).motion
    report = simulate_motion(motion, robot, seed=args.seed)
    summary = report.summary()
    margin = summary["com_margin_m"]["p5"]
    print(f"{'fell' if report.fell else 'stood'} over {summary['duration_s']} s; COM margin p5 {margin * 1e3:.1f} mm")
    return summary


if __name__ == "__main__":
    main()
