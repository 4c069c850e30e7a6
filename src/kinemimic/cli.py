"""The ``kinemimic`` command: ``main(argv=None)`` with one subcommand per module in ``kinemimic.commands``.

Each command module defines ``register(subparsers)``, which adds its parser and sets ``func`` to a function
``run(args) -> int``. Errors: a :class:`~kinemimic.errors.KinemimicError` becomes one line on stderr; bad input
(:class:`InputFormatError`, :class:`ConfigError`, a missing extra) exits 2, a failure while working exits 1.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

from kinemimic.errors import (
    ConfigError,
    InputFormatError,
    KinemimicError,
    MissingExtraError,
    RobotProfileError,
)

#: Subcommand modules, in the order ``--help`` lists them.
COMMAND_MODULES: tuple[str, ...] = (
    "demo",
    "retarget",
    "simulate",
    "export",
    "import_bag",
    "calibrate",
    "run",
    "record",
    "play",
    "edit",
    "virtual_robot",
    "voice",
    "bench",
    "studio",
    "batch",
)

BAD_INPUT = (InputFormatError, ConfigError, MissingExtraError, RobotProfileError)


class _Parser(argparse.ArgumentParser):
    """argparse that exits 2 with one line naming the option at fault."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="kinemimic", description="Program a small humanoid robot by moving in front of a camera.")
    parser.add_argument("--version", action="version", version=f"kinemimic {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(f"kinemimic.commands.{name}")
        except ModuleNotFoundError as exc:  # a command whose module is not part of this build
            if exc.name == f"kinemimic.commands.{name}":
                continue
            raise
        module.register(sub)
    return parser


def _version() -> str:
    from kinemimic import __version__

    return __version__


def main(argv: Sequence[str] | None = None) -> int:
    if not os.environ.get("DISPLAY"):
        os.environ.setdefault("MUJOCO_GL", "egl")  # offscreen rendering; must precede the first mujoco import
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except BAD_INPUT as exc:
        print(f"kinemimic {args.command}: {exc}", file=sys.stderr)
        return 2
    except KinemimicError as exc:
        print(f"kinemimic {args.command}: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        # the reader of our output went away (``| head``): not an error of ours; quiet the interpreter's flush
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
