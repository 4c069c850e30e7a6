"""Retarget a recording onto the robot and write the motion file.

    python examples/01_retarget_a_recording.py [RECORDING] [-o OUT.npz] [--robot mbot|op3]

Without a recording it uses the built-in choreography (a 1.68 m person raising a hand, waving, squatting,
bowing, standing on one leg and kicking). Prints the motion's length and how faithfully the robot follows.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from kinemimic.bench.metrics import fidelity
from kinemimic.pipeline import Pipeline
from kinemimic.robot import RobotModel
from kinemimic.sources import load
from kinemimic.sources.choreography import choreography, demo_people


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("recording", nargs="?", help="MSRC-12, UTKinect, MSR Action3D or BVH file")
    ap.add_argument("-o", "--output", default="motion.npz", help="motion file to write (default motion.npz)")
    ap.add_argument("--robot", default="mbot")
    args = ap.parse_args(argv)

    robot = RobotModel.load(args.robot)
    seq = load(args.recording) if args.recording else choreography(body=demo_people()[0][1])
    result = Pipeline(robot).run(seq)  # every stage: retarget, filters, balance, limits
    result.motion.save(args.output)
    fid = fidelity(robot, result.positions_used, result.motion.q, "show", mask=result.tracked).summary()
    print(f"{len(result.motion)} frames at {result.motion.fps:.0f} fps -> {Path(args.output)}")
    print(f"segment-direction error {fid['mean']:.1f} deg mean, {fid['p95']:.1f} deg p95")
    return {"frames": len(result.motion), "fidelity_deg": fid["mean"], "output": args.output}


if __name__ == "__main__":
    main()
