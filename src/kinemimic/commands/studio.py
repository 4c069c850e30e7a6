"""``kinemimic studio``: the motion studio in a browser (see docs/studio.md)."""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from typing import Any

from kinemimic.commands._common import add_robot, load_robot
from kinemimic.errors import ConfigError, MissingExtraError

DESCRIPTION = """\
The motion studio: a web page showing the robot in 3D from its own model beside the operator's skeleton, to
record takes from a live source into a library of clips, edit them on a timeline (trim, split, delete a range,
speed, mirror, join with a blend, keyframes, undo/redo, every change journalled), check them in physics (falls,
COM margin, self-collision, limits) and play a clip or program on a sink. Reads and writes only inside the
library folder. Ctrl-C stops it (a live run or a play ramps to the safe pose first).
"""


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "studio",
        help="the motion studio in a browser: see, record, edit, check, play",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_robot(p)
    p.add_argument("--library", default="kinemimic-library", metavar="DIR", help="the clip library folder "
                   "(created when missing; default ./kinemimic-library)")  # fmt: skip
    p.add_argument("--source", metavar="S", help="live source preset in the page: file:REC, video:PATH, "
                   "camera:INDEX, udp:[HOST:]PORT or choreography (default)")  # fmt: skip
    p.add_argument("--sink", metavar="K", help="sink preset for playing: sim (default), serial:DEVICE..., null")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8080, help="port (default 8080; 0 picks a free one)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if not 0 <= args.port <= 65535:
        raise ConfigError(f"--port {args.port}: must be 0-65535")
    try:
        import viser  # noqa: F401
    except ModuleNotFoundError:
        raise MissingExtraError("viser", "studio") from None
    from kinemimic.studio.app import Studio

    robot = load_robot(args)
    try:
        studio = Studio(robot, args.library, source=args.source, sink=args.sink, host=args.host, port=args.port)
    except OSError as exc:
        raise ConfigError(f"--host {args.host} --port {args.port}: cannot listen ({exc.strerror or exc})") from None
    print(f"kinemimic studio: {studio.url}  (library {studio.library.root}; Ctrl-C stops)", flush=True)
    done = threading.Event()

    def _stop(*_: Any) -> None:
        done.set()

    saved = signal.signal(signal.SIGTERM, _stop)
    try:
        while not done.wait(0.5):
            pass
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGTERM, saved)
        studio.close()
        print("kinemimic studio: stopped", file=sys.stderr, flush=True)
    return 0
