"""Options and helpers shared by the commands."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from kinemimic.filters import FILTER_CHOICES
from kinemimic.motion import MODES
from kinemimic.pipeline import PipelineSettings, settings_from_options
from kinemimic.robot.model import RobotModel


def add_robot(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--robot",
        default="mbot",
        help="a shipped robot (mbot, op3) or a profile.toml path or its folder (default mbot)",
    )
    p.add_argument(
        "--mjcf",
        metavar="PATH",
        help="the robot's MJCF, instead of the one the profile names or finds "
        "(else $KINEMIMIC_MJCF_<ROBOT>, the shared models folder, mujoco-menagerie)",
    )


def add_pipeline(p: argparse.ArgumentParser) -> None:
    p.add_argument("--mode", default="show", choices=MODES, help="show (same direction) or mirror (face to face)")
    p.add_argument("--no-balance", action="store_true", help="switch the balance stage off")
    p.add_argument(
        "--window",
        type=int,
        default=6,
        help="moving-average window in samples of a 30 Hz sensor (paper: 6, i.e. 0.2 s at any rate)",
    )
    p.add_argument(
        "--leg-window",
        type=int,
        default=18,
        help="moving-average window of the legs, in samples of a 30 Hz sensor (default 18: 0.6 s)",
    )
    p.add_argument(
        "--trunk-window",
        type=int,
        default=30,
        help="moving-average window of the trunk, in samples of a 30 Hz sensor (default 30: 1 s)",
    )
    p.add_argument("--calibration", metavar="FILE", help="calibration offsets (TOML) added to the angles")


def add_filter(p: argparse.ArgumentParser) -> None:
    """``--filter`` of the offline commands (a whole recording): the smoother, by default chosen by the source."""
    p.add_argument(
        "--filter",
        default="auto",
        choices=FILTER_CHOICES,
        help="smoother: auto (the default: by the source, little for motion capture, the paper's average for "
        "sensors), paper (6-sample moving average), one_euro (low lag) or zero_phase (forward-backward, no lag)",
    )


def pipeline_settings(args: argparse.Namespace) -> PipelineSettings:
    """The pipeline's settings from the options :func:`add_pipeline` adds."""
    return settings_from_options(
        mode=args.mode,
        no_balance=args.no_balance,
        window=args.window,
        leg_window=args.leg_window,
        trunk_window=args.trunk_window,
        calibration=getattr(args, "calibration", None),
        filter=getattr(args, "filter", "paper"),
    )


def load_robot(args: argparse.Namespace) -> RobotModel:
    return RobotModel.load(args.robot, mjcf=getattr(args, "mjcf", None))


def emit_json(obj: dict[str, Any]) -> None:
    json.dump(obj, sys.stdout, indent=None, separators=(",", ":"), default=float)
    sys.stdout.write("\n")
