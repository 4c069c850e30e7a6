"""Drive the virtual robot live over a serial link, as the real robot is driven.

    python examples/03_drive_the_virtual_robot.py [--seconds S]

A simulated robot listens behind a pseudo-terminal; the 50 Hz loop imitates the built-in choreography and
sends every command to it in the robot's native wire protocol. Prints how many frames the robot decoded.
"""

from __future__ import annotations

import argparse
import threading

from kinemimic.pipeline import Pipeline
from kinemimic.robot import RobotModel
from kinemimic.runtime import OperatorSettings, Runtime, RuntimeSettings
from kinemimic.sim.virtual_robot import VirtualRobot
from kinemimic.sinks import parse_sink
from kinemimic.sources.choreography import choreography, demo_people
from kinemimic.sources.live import Scene, ScenePlayer, Track


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=4.0, help="how long to run (s)")
    args = ap.parse_args(argv)

    robot = RobotModel.load("mbot")
    ports: list[str] = []
    vr = VirtualRobot(robot, "native", "pty", on_port=ports.append)  # the robot's end of the link
    vr.open()
    thread = threading.Thread(target=vr.run, daemon=True)
    thread.start()
    try:
        sink = parse_sink(f"serial:{ports[-1]}?protocol=native", robot)
        source = ScenePlayer(Scene([Track(choreography(body=demo_people()[0][1]))]))
        settings = RuntimeSettings(operator=OperatorSettings(policy="first"))  # one person: no raised hand needed
        result = Runtime(Pipeline(robot), source, [sink], settings=settings).run(duration_s=args.seconds)
    finally:
        vr.stop()
        thread.join(5.0)
    summary = vr.summary()
    print(f"loop ended ({result.reason}); the robot decoded {summary['frames']} frames, fell: {summary['fell']}")
    return {"frames": summary["frames"], "reason": result.reason, "fell": summary["fell"]}


if __name__ == "__main__":
    main()
