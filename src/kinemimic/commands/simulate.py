"""``kinemimic simulate MOTION.npz``: replay a motion in MuJoCo physics."""

from __future__ import annotations

import argparse

from kinemimic.commands._common import add_robot, emit_json, load_robot
from kinemimic.errors import ConfigError
from kinemimic.motion import Motion


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("simulate", help="replay a motion in MuJoCo physics: did it fall, when, COM margin")
    p.add_argument("motion", help="motion file (.npz)")
    p.add_argument("--seed", type=int, default=0, help="seed of the servo backlash draw")
    p.add_argument("--video", metavar="OUT.mp4", help="render the run to a video (needs imageio[ffmpeg])")
    p.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    add_robot(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from kinemimic.batch.work import simulate_file

    motion = Motion.load(args.motion)
    robot = (
        load_robot(args)
        if args.robot != "mbot" or motion.robot == "mbot"
        else load_robot(argparse.Namespace(robot=motion.robot))
    )
    if motion.joint_names != robot.joint_names:
        raise ConfigError(f"--robot {args.robot}: {args.motion} holds joints of {motion.robot!r}")
    from kinemimic.sim.self_collision import SelfCollisionDetector, SelfCollisionLog

    writer = None
    collisions = SelfCollisionDetector(robot)
    log = SelfCollisionLog()
    if args.video:
        from kinemimic.sim.report import VideoWriter

        writer = VideoWriter(args.video, robot)

    def callback(sim: object, t: float) -> None:
        collisions.log_qpos(log, t, sim.data.qpos)  # type: ignore[attr-defined]
        if writer is not None:
            writer.frame(sim, t)

    try:
        s = simulate_file(motion, robot, seed=args.seed, frame_callback=callback).summary
    finally:
        if writer is not None:
            writer.close()
    s = {**s, "self_collisions": log.finish().summary(bodies_checked=collisions.bodies_checked)}
    if args.json:
        emit_json(s)
    else:
        state = f"FELL at {s['fall_time_s']:.2f} s" if s["fell"] else "stayed on its feet"
        m = s["com_margin_m"]
        print(
            f"{args.motion}: {robot.name} {state} over {s['duration_s']:.1f} s; "
            f"COM margin min {1000 * (m['min'] or 0):.1f} mm, p5 {1000 * (m['p5'] or 0):.1f} mm; "
            f"foot slip {1000 * s['foot_slip_m']:.1f} mm; "
            f"{s['self_collisions']['count']} self-collision(s)"
        )
    return 0
