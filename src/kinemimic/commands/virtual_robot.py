"""``kinemimic virtual-robot --port P``: the MuJoCo physics robot behind a serial device."""

from __future__ import annotations

import argparse
import contextlib
import signal
import sys
import threading
from collections.abc import Iterator
from typing import TYPE_CHECKING

from kinemimic.commands._common import add_robot, emit_json, load_robot
from kinemimic.errors import ConfigError
from kinemimic.servo import PROTOCOL_NAMES

if TYPE_CHECKING:
    from kinemimic.sim.virtual_robot import VirtualRobot

DESCRIPTION = """\
A simulated robot behind a serial device: decodes the frames a `kinemimic run --sink serial:...` sends,
drives the MuJoCo physics robot with them at 50 Hz (servos hold the last target between frames), and on exit
reports the frames received, CRC errors and whether the robot fell.

--port pty makes a pseudo-terminal pair and prints its slave path on stderr (and to --port-file); connect
with `kinemimic run --sink serial:PATH`. The run ends after --duration, on Ctrl-C / SIGTERM, or when the
sender has hung up for longer than --grace. SIGUSR1 drops the connection and, --replug-down seconds later,
makes a new pty (re-pointing --link): a robot that goes away and comes back.
"""


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "virtual-robot",
        help="a simulated robot behind a serial port",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--port",
        required=True,
        help="serial device or pyserial URL to read, or 'pty' to make a pseudo-terminal pair",
    )
    p.add_argument("--protocol", default="native", choices=PROTOCOL_NAMES, help="wire format (default native)")
    p.add_argument("--baud", type=int, default=115200, help="bits per second of a real device (default 115200)")
    add_robot(p)
    p.add_argument("--duration", type=float, metavar="SEC", help="stop after SEC seconds (default: run on)")
    p.add_argument(
        "--grace",
        type=float,
        default=2.0,
        metavar="SEC",
        help="end when the sender has been gone this long (default 2 s; once it connected)",
    )
    p.add_argument("--port-file", metavar="FILE", help="write the path to connect to into FILE (atomically)")
    p.add_argument(
        "--link",
        metavar="PATH",
        help="with --port pty: keep a symlink PATH to the current pty (follows SIGUSR1 replugs)",
    )
    p.add_argument(
        "--replug-down",
        type=float,
        default=0.5,
        metavar="SEC",
        help="on SIGUSR1, stay away this long before the new pty appears (default 0.5 s)",
    )
    p.add_argument("--log", metavar="DECODED.npz", help="write every decoded frame (time, seq, angles) here")
    p.add_argument(
        "--calibration",
        metavar="FILE",
        help="the simulated robot's servo horn offsets (TOML), as on the physical robot",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the servo backlash draw")
    p.add_argument("--no-backlash", action="store_true", help="ideal servos (no backlash)")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout at the end")
    p.set_defaults(func=run)


@contextlib.contextmanager
def _signals(vr: VirtualRobot) -> Iterator[None]:
    """SIGINT / SIGTERM stop the robot, SIGUSR1 replugs it (main thread only; elsewhere nothing)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    handlers = {signal.SIGINT: lambda *_: vr.stop(), signal.SIGTERM: lambda *_: vr.stop()}
    if hasattr(signal, "SIGUSR1"):
        handlers[signal.SIGUSR1] = lambda *_: vr.replug()
    saved = {sig: signal.signal(sig, h) for sig, h in handlers.items()}
    try:
        yield
    finally:
        for sig, h in saved.items():
            signal.signal(sig, h)


def run(args: argparse.Namespace) -> int:
    from kinemimic.calibration import Calibration
    from kinemimic.sim.virtual_robot import VirtualRobot

    if args.duration is not None and not args.duration >= 0:
        raise ConfigError(f"--duration {args.duration}: must be >= 0 s")
    if args.baud < 1:
        raise ConfigError(f"--baud {args.baud}: must be positive")
    robot = load_robot(args)
    calibration = Calibration.load(args.calibration, robot.joint_names) if args.calibration else None

    def announce(path: str) -> None:
        print(
            f"virtual-robot: listening on {path} ({args.protocol}); connect with "
            f"kinemimic run --sink serial:{path}?protocol={args.protocol}",
            file=sys.stderr,
            flush=True,
        )

    vr = VirtualRobot(
        robot,
        args.protocol,
        args.port,
        baud=args.baud,
        calibration=calibration,
        seed=args.seed,
        backlash=not args.no_backlash,
        grace_s=args.grace,
        link_path=args.link,
        port_file=args.port_file,
        keep_log=bool(args.log),
        on_port=announce,
        replug_down_s=args.replug_down,
    )
    with _signals(vr):
        result = vr.run(args.duration)
    s = result.summary
    if args.log:
        vr.save_log(args.log)
    if args.json:
        emit_json(s)
    else:
        state = f"FELL at {s['fall_time_s']:.2f} s" if s["fell"] else "stayed on its feet"
        print(
            f"virtual-robot: {s['frames']} frames in {s['duration_s']:.1f} s "
            f"({s['crc_errors']} CRC errors, {s['bad_frames']} bad frames, {s['frames_missing']} missing "
            f"by seq); {robot.name} {state}, max tilt {s['max_tilt_deg']:.1f} deg; ended: {result.reason}"
        )
    return 1 if result.reason == "reader_failed" else 0
