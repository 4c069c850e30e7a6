"""``kinemimic edit IN.npz -o OUT.npz [ops...]``: edit a motion file without the studio.

The operations run in the order given on the command line, each on the result of the one before:
``--trim START:END`` (s; either side may be empty), ``--speed X`` (X times as fast, within the velocity
limits), ``--mirror``, ``--concat B.npz`` with an optional ``--blend S`` right after it (s, default 0.5),
``--keyframe T JOINT=DEG[,JOINT=DEG...]`` (the pose held at T s, blended over ``--window`` s each side),
``--delete START:END`` (that range cut out and the rest joined, with an optional ``--blend S`` right after it).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

from kinemimic.commands._common import emit_json
from kinemimic.errors import ConfigError, InputFormatError
from kinemimic.motion import Motion

DEFAULT_BLEND_S = 0.5


class _Op(argparse.Action):
    """Appends ``(option, values)`` to ``args.ops`` so the operations keep their command-line order."""

    def __call__(self, parser: Any, ns: argparse.Namespace, values: Any, option_string: str | None = None) -> None:
        ops = list(getattr(ns, "ops", None) or [])
        ops.append((self.dest, values))
        ns.ops = ops


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "edit",
        help="trim, re-time, mirror, join and keyframe a motion file",
        description="Edit a motion file: the operations run in the order given, each on the result of the one "
        "before; the result is written atomically to OUT.",
    )
    p.add_argument("motion", metavar="IN.npz", help="the motion file to edit")
    p.add_argument("-o", "--output", required=True, metavar="OUT.npz", help="the motion file to write")
    p.add_argument("--trim", action=_Op, metavar="START:END", help="keep START to END s (either may be empty)")
    p.add_argument("--speed", action=_Op, metavar="X", help="play X times as fast (0.5: half speed), within limits")
    p.add_argument("--mirror", action=_Op, nargs=0, help="swap left and right (face-to-face mirror)")
    p.add_argument("--concat", action=_Op, metavar="B.npz", help="append motion B, blended in over --blend s")
    p.add_argument(
        "--delete", action=_Op, metavar="START:END", help="cut START to END s out and join the rest, blended"
    )
    p.add_argument(
        "--blend",
        action=_Op,
        metavar="S",
        help=f"after --concat or --delete: the blend across the join, s (default {DEFAULT_BLEND_S})",
    )
    p.add_argument(
        "--keyframe", action=_Op, nargs=2, metavar=("T", "JOINT=DEG[,...]"), help="hold these angles (deg) at T s"
    )
    p.add_argument("--window", type=float, default=0.5, metavar="S", help="a keyframe's blend each side (s, 0.5)")
    p.add_argument("--robot", help="a shipped robot or a profile.toml path (default: the motion's robot)")
    p.add_argument("--json", action="store_true", help="print frames, duration_s, fps, robot and the limit hits")
    p.set_defaults(func=run, ops=[])


def _float(opt: str, text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise ConfigError(f"{opt} {text!r}: not a number") from None
    if not np.isfinite(v):
        raise ConfigError(f"{opt} {text!r}: not a finite number")
    return v


def _trim_range(text: str, duration: float) -> tuple[float, float]:
    start, sep, end = text.partition(":")
    if not sep:
        raise ConfigError(f"--trim {text!r}: give START:END in seconds (either may be empty)")
    a = _float("--trim", start) if start.strip() else 0.0
    b = _float("--trim", end) if end.strip() else duration
    return a, b


def _pose(text: str, motion: Motion) -> dict[str, float]:
    pose: dict[str, float] = {}
    for item in text.split(","):
        name, eq, deg = item.partition("=")
        name = name.strip()
        if not eq or not name:
            raise ConfigError(f"--keyframe {text!r}: give JOINT=DEG[,JOINT=DEG...]")
        if name not in motion.joint_names:
            raise ConfigError(f"--keyframe: no joint {name!r} (joints: {', '.join(motion.joint_names)})")
        pose[name] = float(np.deg2rad(_float("--keyframe", deg)))
    return pose


def _load(path: str, robot: Any, what: str) -> Motion:
    from kinemimic.editing.library import read_motion

    m = read_motion(path)
    if robot is not None and m.joint_names != tuple(robot.joint_names):
        raise InputFormatError(path, None, f"{what} holds joints of robot {m.robot!r}, not of {robot.name!r}")
    return m


def run(args: argparse.Namespace) -> int:
    from kinemimic import editing
    from kinemimic.robot import RobotModel

    out = Path(args.output)
    if out.suffix.lower() != ".npz":
        raise ConfigError(f"-o {args.output}: the motion file must end in .npz")
    motion = _load(args.motion, None, "the motion")
    robot = RobotModel.load(args.robot or motion.robot)
    if motion.joint_names != tuple(robot.joint_names):
        raise InputFormatError(args.motion, None, f"holds joints of robot {motion.robot!r}, not of {robot.name!r}")
    if not (np.isfinite(args.window) and args.window > 0):
        raise ConfigError(f"--window {args.window}: must be > 0 s")
    # a --blend belongs to the --concat or --delete right before it
    plan: list[tuple[str, Any]] = []
    for op, val in args.ops:
        if op == "blend":
            if not plan or plan[-1][0] not in ("concat", "delete") or plan[-1][1][1] is not None:
                raise ConfigError("--blend must follow a --concat or a --delete")
            plan[-1] = (plan[-1][0], (plan[-1][1][0], _float("--blend", val)))
        elif op in ("concat", "delete"):
            plan.append((op, (val, None)))
        else:
            plan.append((op, val))
    if not plan:
        raise ConfigError("no operation given: use --trim, --speed, --mirror, --concat, --delete or --keyframe")
    notes: list[str] = []
    try:
        for op, val in plan:
            if op == "trim":
                a, b = _trim_range(val, motion.duration_s)
                motion = editing.trim(motion, a, b)
            elif op == "speed":
                res = editing.speed(motion, _float("--speed", val), robot)
                motion = res.motion
                notes += list(res.notes)
            elif op == "mirror":
                motion = editing.mirror(motion, robot)
            elif op == "concat":
                path, blend = val
                other = _load(path, robot, "--concat " + path)
                blend = DEFAULT_BLEND_S if blend is None else blend
                motion = editing.concat(motion, other, min(blend, other.duration_s))
            elif op == "delete":
                text, blend = val
                a, b = _trim_range(text, motion.duration_s)
                motion = editing.delete_range(motion, a, b, DEFAULT_BLEND_S if blend is None else blend)
            elif op == "keyframe":
                t_text, pose_text = val
                kt, pose = _float("--keyframe", t_text), _pose(pose_text, motion)
                wide = {
                    j: w
                    for j, w in editing.keyframe_windows(motion, kt, pose, robot, args.window).items()
                    if w > args.window + 1e-9
                }
                motion = editing.keyframe(motion, kt, pose, robot, window_s=args.window)
                if wide:
                    said = ", ".join(f"{j} {w:.2f} s" for j, w in wide.items())
                    notes.append(f"keyframe at {kt:g} s: window widened to keep the velocity limits ({said})")
    except editing.EditError as exc:
        raise ConfigError(f"--{op}: {exc}") from None
    motion.save(out)
    hits = editing.limit_hits(motion, robot)
    vhits = editing.velocity_limit_hits(motion, robot)
    for n in notes:
        print(f"kinemimic edit: {n}", file=sys.stderr)
    if args.json:
        emit_json(
            {
                "output": str(out),
                "frames": len(motion),
                "duration_s": round(motion.duration_s, 4),
                "fps": motion.fps,
                "robot": motion.robot,
                "limit_hits": [h.as_dict() for h in hits],
                "velocity_limit_hits": [h.as_dict() for h in vhits],
                "notes": notes,
            }
        )
    else:
        print(
            f"{out}: {len(motion)} frames, {motion.duration_s:.2f} s at {motion.fps:g} fps ({robot.name}); "
            f"{len(hits)} position-limit and {len(vhits)} velocity-limit stretch(es)"
        )
    return 0
