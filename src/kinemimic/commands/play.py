"""``kinemimic play MOTION.npz --sink K``: replay a recorded motion at 50 Hz, ending in the safe pose
(:class:`~kinemimic.runtime.player.MotionPlayer`)."""

from __future__ import annotations

import argparse
import sys

import numpy as np
from numpy.typing import NDArray

from kinemimic.commands._common import emit_json
from kinemimic.errors import ConfigError
from kinemimic.motion import Motion

FloatArray = NDArray[np.float64]

# ------------------------------------------------------------------------------------------------------------
# The command.


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "play",
        help="replay a motion file at 50 Hz to a sink",
        description="Replay a motion (from `kinemimic record` or `retarget`) at 50 Hz through "
        "the joint and velocity limits (and the calibration, on serial sinks) to "
        "the sinks, from and back to the safe standing pose.",
    )
    p.add_argument("motion", help="motion file (.npz) or program (.program: clips and pauses of a library)")
    p.add_argument("--library", metavar="DIR", help="a program's clip library (default: the one it is in)")
    p.add_argument(
        "--sink",
        action="append",
        required=True,
        metavar="K",
        help="serial:DEVICE[?protocol=P&baud=B], sim, file:OUT.npz, foxglove[:PORT] or null (repeatable)",
    )
    p.add_argument("--speed", type=float, default=1.0, help="play X times faster (default 1)")
    p.add_argument("--loop", action="store_true", help="start over at the end (until Ctrl-C or --duration)")
    p.add_argument("--duration", type=float, metavar="SEC", help="end after SEC seconds")
    p.add_argument(
        "--ramp",
        type=float,
        default=1.5,
        metavar="SEC",
        help="least time of the ramps from and to the standing pose (default 1.5 s)",
    )
    p.add_argument("--calibration", metavar="FILE", help="calibration offsets (TOML) for the serial sinks")
    p.add_argument("--robot", help="a shipped robot or a profile.toml path (default: the motion's robot)")
    p.add_argument("--json", action="store_true", help="print one JSON summary on stdout")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from kinemimic.commands.run import (
        build_sinks,
        describe_sinks,
        load_calibration,
        sink_errors,
        stop_on_sigterm,
    )
    from kinemimic.editing.program import is_program, program_motion
    from kinemimic.robot import RobotModel
    from kinemimic.runtime import KeyboardCommands, MonotonicClock
    from kinemimic.runtime.player import MotionPlayer
    from kinemimic.sinks import close_all, sink_report

    if is_program(args.motion):
        motion, notes = program_motion(args.motion, args.library, args.robot)
        for note in notes:
            print(f"kinemimic play: {note}", file=sys.stderr)
    else:
        motion = Motion.load(args.motion)
    robot = RobotModel.load(args.robot or motion.robot)
    if motion.joint_names != robot.joint_names:
        raise ConfigError(f"--robot {args.robot or motion.robot}: {args.motion} holds joints of {motion.robot!r}")
    calibration = load_calibration(args, robot)
    clock = MonotonicClock()
    sinks = build_sinks(args.sink, robot, calibration, clock, motion.mode, str(args.motion))
    keys = None
    try:
        player = MotionPlayer(motion, robot, sinks, clock=clock, speed=args.speed, loop=args.loop, ramp_s=args.ramp)
    except BaseException:
        close_all(sinks)
        raise
    try:
        keys = KeyboardCommands.for_stdin(player.commands)
        if keys is not None:
            keys.start()
            print("keys: o or s ends the playback; Ctrl-C too", file=sys.stderr, flush=True)
        with stop_on_sigterm(player.stop):
            result = player.run(args.duration)
    finally:
        if keys is not None:
            keys.close()
    sink_errors(sinks)
    reports = [sink_report(s) for s in sinks]
    st = player.stats.as_dict()
    summary = {
        "motion": str(args.motion),
        "reason": result.reason,
        "ticks": result.ticks,
        "missed_ticks": result.missed,
        "frames": result.frames,
        "loops": result.loops,
        "duration_s": round(result.duration_s, 3),
        "sink_errors": result.sink_errors,
        "jitter_ms": st["jitter_ms"],
        "compute_ms": st["compute_ms"],
        "sinks": reports,
    }
    if args.json:
        emit_json(summary)
    else:
        j = st["jitter_ms"]["p99"]
        print(
            f"play: {result.frames} motion frames ({result.ticks} ticks with the ramps) in "
            f"{result.duration_s:.1f} s, ended by {result.reason}; {result.missed} missed; jitter p99 "
            f"{'-' if j is None else f'{j:.2f}'} ms"
        )
        for line in describe_sinks(reports):
            print(line)
    return 0
