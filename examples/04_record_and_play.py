"""Record a take by imitation, then play it back on the simulated robot as a program.

    python examples/04_record_and_play.py [-o TAKE.npz]

The loop imitates the built-in choreography for a few seconds into a motion file (a file sink); the motion is
then played, in real time, on the physics robot (a sim sink), ending in the safe standing pose.
"""

from __future__ import annotations

import argparse

from kinemimic.motion import Motion
from kinemimic.pipeline import Pipeline
from kinemimic.robot import RobotModel
from kinemimic.runtime import OperatorSettings, Runtime, RuntimeSettings
from kinemimic.runtime.player import MotionPlayer
from kinemimic.sinks import parse_sink
from kinemimic.sources.choreography import choreography, demo_people
from kinemimic.sources.live import Scene, ScenePlayer, Track


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("-o", "--output", default="take.npz", help="the take (default take.npz)")
    ap.add_argument("--seconds", type=float, default=3.0, help="how long to record (s)")
    args = ap.parse_args(argv)

    robot = RobotModel.load("mbot")
    source = ScenePlayer(Scene([Track(choreography(body=demo_people()[0][1]))]))
    settings = RuntimeSettings(operator=OperatorSettings(policy="first"))
    Runtime(Pipeline(robot), source, [parse_sink(f"file:{args.output}", robot)], settings=settings).run(
        duration_s=args.seconds
    )
    take = Motion.load(args.output)

    sim = parse_sink("sim", robot)
    played = MotionPlayer(take, robot, [sim]).run()  # closes the sink at the end
    print(f"recorded {len(take)} frames ({take.duration_s:.1f} s); played: {played.reason}, fell: {sim.fell}")
    return {"frames": len(take), "reason": played.reason, "fell": sim.fell}


if __name__ == "__main__":
    main()
