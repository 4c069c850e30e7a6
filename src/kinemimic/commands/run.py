"""``kinemimic run --source S --sink K``: live imitation at 50 Hz, and the parts ``record`` shares with it."""

from __future__ import annotations

import argparse
import contextlib
import importlib
import signal
import sys
import threading
from collections.abc import Iterator, Sequence
from dataclasses import replace
from typing import Any

from kinemimic.commands._common import add_pipeline, add_robot, emit_json, load_robot, pipeline_settings
from kinemimic.commands.operator_report import announce_operator, check_operator
from kinemimic.errors import ConfigError, KinemimicError, LinkError, MissingExtraError

DESCRIPTION = """\
Live imitation: skeletons from a source drive the robot through the whole pipeline at 50 Hz (absolute
deadlines), to one or more sinks. Sources: file:REC[?loop=1], camera:INDEX, video:PATH, udp:[HOST:]PORT.
Sinks: serial:DEVICE[?protocol=native|ssc32|maestro|dynamixel&baud=B], sim[?seed=N&imu=1], file:OUT.npz,
foxglove[:PORT] (a live view in the Foxglove app), null. On a terminal, keys send commands: s stop, g go,
o off, n next operator, m mirror, v show. Ctrl-C (or SIGTERM) ends the run in the robot's safe standing pose.
"""


# ------------------------------------------------------------------------------------------------------------
# Options and building blocks shared with ``record``.


def add_live_options(p: argparse.ArgumentParser) -> None:
    """``--source``, robot and pipeline options, ``--skeleton``, ``--operator``, ``--rt-priority``."""
    p.add_argument(
        "--source",
        required=True,
        metavar="S",
        help="file:REC[?loop=1], camera:INDEX, video:PATH or udp:[HOST:]PORT",
    )
    add_robot(p)
    add_pipeline(p)
    p.add_argument(
        "--skeleton",
        default="hold",
        choices=("hold", "interpolate"),
        help="between skeleton frames: hold the latest (paper) or interpolate the last two",
    )
    p.add_argument(
        "--operator",
        default="auto",
        choices=("auto", "raise_hand", "first"),
        help="who leads: auto (default: one person in view after 1 s; of several, whoever raises a hand for "
        "0.5 s), raise_hand (always the gesture) or first (the first body seen)",
    )
    p.add_argument(
        "--allow-empty",
        action="store_true",
        help="a take in which nobody was the operator is not an error (exit 0)",
    )
    p.add_argument(
        "--rt-priority",
        type=int,
        metavar="N",
        help="SCHED_FIFO priority 1-99 for the loop (Linux, needs CAP_SYS_NICE); else normal",
    )


def runtime_settings(args: argparse.Namespace) -> Any:
    from kinemimic.runtime import OperatorSettings, RuntimeSettings

    return RuntimeSettings(
        skeleton=args.skeleton,
        operator=OperatorSettings(policy=args.operator),
        realtime_priority=args.rt_priority,
    )


def load_calibration(args: argparse.Namespace, robot: Any) -> Any:
    """The ``--calibration`` file for ``robot``, or None."""
    if not getattr(args, "calibration", None):
        return None
    from kinemimic.calibration import Calibration

    return Calibration.load(args.calibration, robot.joint_names)


def build_pipeline(args: argparse.Namespace, robot: Any) -> Any:
    """The pipeline without calibration: the serial sinks add it (the physics robot and motion files get
    the model's angles)."""
    from kinemimic.pipeline import Pipeline

    settings = replace(pipeline_settings(argparse.Namespace(**{**vars(args), "calibration": None})), calibration_rad={})
    pipeline = Pipeline(robot, settings)
    warm_up(pipeline)
    return pipeline


def warm_up(pipeline: Any) -> None:
    """:meth:`kinemimic.pipeline.Pipeline.warm_up` (or the wrapped pipeline's)."""
    pipeline.warm_up()


def build_sinks(specs: Sequence[str], robot: Any, calibration: Any, clock: Any, mode: str, source: str) -> list[Any]:
    """:func:`kinemimic.sinks.parse_sinks`, a serial device not open yet said on stderr."""
    from kinemimic.sinks import parse_sinks

    return parse_sinks(specs, robot, calibration, clock, mode, source, warn=lambda m: print(m, file=sys.stderr))


def with_imu_feedback(pipeline: Any, sinks: Sequence[Any]) -> Any:
    """The pipeline fed the IMU of the first ``sim?imu=1`` sink, or the pipeline itself."""
    from kinemimic.pipeline import ImuFeedback
    from kinemimic.sinks import SimSink

    for sink in sinks:
        if isinstance(sink, SimSink) and sink.imu:
            return ImuFeedback(pipeline, sink.measured_up, sink.measured_gyro)
    return pipeline


def start_voice(commands: Any) -> Any:
    """A started :class:`kinemimic.voice.VoiceListener` feeding ``commands``; a missing module, model or
    microphone is a one-line :class:`ConfigError` / :class:`MissingExtraError`."""
    try:
        voice = importlib.import_module("kinemimic.voice")
    except ModuleNotFoundError as exc:
        if exc.name == "kinemimic.voice":
            raise ConfigError("--voice: this build of kinemimic has no voice commands") from None
        raise MissingExtraError(exc.name or "pocketsphinx", "voice") from None
    listener_cls = getattr(voice, "VoiceListener", None)
    if listener_cls is None:
        raise ConfigError("--voice: kinemimic.voice has no VoiceListener")
    try:
        listener = listener_cls(commands)
        listener.start()
    except LinkError as exc:  # no microphone: the option cannot be honoured
        raise ConfigError(f"--voice: {exc}") from None
    except KinemimicError:
        raise
    except Exception as exc:  # a missing microphone, PortAudio errors: one line, not a traceback
        text = (str(exc).strip().splitlines() or [""])[0]
        raise ConfigError(f"--voice: cannot listen: {type(exc).__name__}: {text}".rstrip(": ")) from None
    return listener


@contextlib.contextmanager
def stop_on_sigterm(stop: Any) -> Iterator[None]:
    """SIGTERM calls ``stop()`` (the run ramps to the safe pose) while inside; main thread only."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    saved = signal.signal(signal.SIGTERM, lambda *_: stop())
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, saved)


def _close_quietly(obj: Any) -> None:
    if obj is not None:
        with contextlib.suppress(Exception):
            obj.close()


def sink_errors(sinks: Sequence[Any]) -> None:
    """Raise for a file sink that could not write its motion."""
    from kinemimic.sinks import FileSink

    for sink in sinks:
        if isinstance(sink, FileSink) and sink.error is not None:
            raise KinemimicError(f"{sink.path}: could not write the motion: {sink.error}")


def _ms(d: dict[str, Any] | None, key: str) -> str:
    v = None if d is None else d.get(key)
    return "-" if v is None else f"{v:.2f}"


def describe_sinks(reports: Sequence[dict[str, Any]]) -> list[str]:
    lines = []
    for r in reports:
        kind = r.get("sink")
        if kind == "serial":
            unsent = r["frames_dropped"] + r["skipped_while_disconnected"]
            lines.append(
                f"  serial {r['device']} ({r['protocol']}): {r['frames_written']} frames written, "
                f"{r['reconnects']} reconnects, {unsent} not sent; tick to bytes p99 "
                f"{_ms(r.get('tick_to_write_ms'), 'p99')} ms"
                + (f"; never connected: {r['last_error']}" if not r["frames_written"] else "")
            )
        elif kind == "sim":
            state = f"FELL at {r['fall_time_s']:.2f} s" if r["fell"] else "stayed on its feet"
            lines.append(f"  sim: {state} (max tilt {r['max_tilt_deg']:.1f} deg, {r['steps']} steps)")
        elif kind == "foxglove":
            idle = f", {r['unwatched']} while no viewer was subscribed" if r.get("unwatched") else ""
            lines.append(f"  foxglove {r['url']}: {r['published']} of {r['commands']} commands published{idle}")
        elif kind == "file":
            written = "" if r["written"] else " NOT written"
            lines.append(f"  file {r['path']}: {r['frames']} frames{written}")
        else:
            lines.append(f"  {kind}")
    return lines


# ------------------------------------------------------------------------------------------------------------
# The command.


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "run",
        help="live imitation at 50 Hz",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_live_options(p)
    p.add_argument(
        "--sink",
        action="append",
        required=True,
        metavar="K",
        help="serial:DEVICE[?protocol=P&baud=B], sim[?seed=N&imu=1], file:OUT.npz, foxglove[:PORT] or null "
        "(repeat for several)",
    )
    p.add_argument("--duration", type=float, metavar="SEC", help="end after SEC seconds (default: run on)")
    p.add_argument("--voice", action="store_true", help="spoken commands too (needs kinemimic[voice])")
    p.add_argument("--stats-json", metavar="FILE", help="write the loop statistics to FILE (JSON, atomically)")
    p.add_argument("--json", action="store_true", help="print one JSON summary on stdout")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from kinemimic.runtime import KeyboardCommands, MonotonicClock, Runtime
    from kinemimic.sinks import close_all, sink_report
    from kinemimic.sources.live import parse_source

    if args.duration is not None and not args.duration >= 0:
        raise ConfigError(f"--duration {args.duration}: must be >= 0 s")
    settings = runtime_settings(args)
    robot = load_robot(args)
    calibration = load_calibration(args, robot)
    pipeline = build_pipeline(args, robot)
    clock = MonotonicClock()
    source = parse_source(args.source, clock=clock)
    sinks: list[Any] = []
    keys = voice = None
    started = False  # from rt.run on, the runtime closes the source and the sinks
    try:
        sinks = build_sinks(args.sink, robot, calibration, clock, pipeline.mode, args.source)
        from kinemimic.runtime.skeleton_tap import tap_skeletons

        pipe = tap_skeletons(with_imu_feedback(pipeline, sinks), sinks)  # the skeletons to the sinks that show them
        rt = Runtime(pipe, source, sinks, clock=clock, settings=settings)
        if args.voice:
            voice = start_voice(rt.commands)
        keys = KeyboardCommands.for_stdin(
            rt.commands, on_command=lambda c: print(f"[{c}]", file=sys.stderr, flush=True)
        )
        if keys is not None:
            keys.start()
            print(
                "keys: s stop, g go, o off, n next operator, m mirror, v show; Ctrl-C ends",
                file=sys.stderr,
                flush=True,
            )
        started = True
        announce_operator(rt)
        with stop_on_sigterm(rt.stop):
            result = rt.run(args.duration)
    finally:
        _close_quietly(keys)
        _close_quietly(voice)
        if not started:
            close_all(sinks)
            _close_quietly(source)
    stats = rt.stats()
    reports = [sink_report(s) for s in sinks]
    summary = {
        "reason": result.reason,
        "ticks": result.ticks,
        "duration_s": round(result.duration_s, 3),
        **{
            k: stats[k]
            for k in (
                "missed_ticks",
                "jitter_ms",
                "compute_ms",
                "latency_ms",
                "period_ms",
                "frames",
                "operator_frames",
                "velocity_clamped",
                "realtime",
            )
        },
        **{k: stats[k] for k in ("pose_ms", "camera_to_wire_ms") if k in stats},
        "operator_s": stats["operator"]["seconds"],
        "operator_changes": stats["operator"]["changes"],
        "operator_ids": stats["operator"]["ids"],
        "sinks": reports,
    }
    if args.stats_json:
        from kinemimic.atomic import write_json

        write_json(args.stats_json, {**summary, "runtime": stats})
    sink_errors(sinks)
    if args.json:
        emit_json(summary)
    else:
        j, c, lat = stats["jitter_ms"], stats["compute_ms"], stats["latency_ms"]
        print(
            f"run: {result.ticks} ticks in {result.duration_s:.1f} s, ended by {result.reason}; "
            f"{stats['missed_ticks']} missed; jitter p99 {_ms(j, 'p99')} ms; compute p50/p99 "
            f"{_ms(c, 'p50')}/{_ms(c, 'p99')} ms; latency p50/p99 {_ms(lat, 'p50')}/{_ms(lat, 'p99')} ms; "
            f"{stats['operator_frames']} operator frames of {stats['frames']}"
        )
        for line in describe_sinks(reports):
            print(line)
    return check_operator(summary, args.allow_empty, "run")
