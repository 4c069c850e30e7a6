"""``kinemimic record --source S -o OUT.npz``: interactive programming — a countdown, then the pipeline's
commands recorded as a motion (while the robot, given ``--sink``, imitates live)."""

from __future__ import annotations

import argparse
import sys
import threading
from collections.abc import Callable
from typing import Any

from kinemimic.commands._common import emit_json, load_robot
from kinemimic.commands.operator_report import announce_operator, check_operator, operator_summary
from kinemimic.commands.run import (
    add_live_options,
    build_pipeline,
    build_sinks,
    describe_sinks,
    load_calibration,
    runtime_settings,
    sink_errors,
    start_voice,
    stop_on_sigterm,
)
from kinemimic.errors import ConfigError, KinemimicError
from kinemimic.motion import JointCommand
from kinemimic.runtime.commands import KeyboardCommands, command_for_key

DESCRIPTION = """\
Interactive programming: after a countdown, the commands the pipeline sends the robot are recorded until
Enter or s is pressed (on a terminal), --duration passes, the source ends or Ctrl-C; then the motion is
written atomically to OUT.npz (replay it with `kinemimic play OUT.npz --sink K`). With --sink the robot
imitates live meanwhile. Other keys: o off, n next operator, m mirror, v show, g go.
"""

COUNTDOWN = "countdown"
RECORDING = "recording"
DONE = "done"


class RecordingGate:
    """A sink in front of a :class:`~kinemimic.sinks.MotionRecorder`: from the first command it counts down
    ``countdown_s`` s (runtime clock), then lets commands through until ``duration_s`` s have been recorded,
    :meth:`request_stop` is called (any thread: the keyboard), or ``ending()`` says the run is ending (Ctrl-C,
    ``off``, the source's end: the ramp into the safe pose is not part of the motion). When it stops it calls
    ``on_done()`` (the run's stop). Both edges allow half a tick of jitter, so ``duration_s`` at 50 Hz keeps
    ``50 * duration_s`` frames (less any missed tick). ``on_event(kind, value)`` reports
    ``("countdown", seconds_left)``, ``("recording", duration_s)`` and ``("stopped", frames)``, on the loop's
    thread."""

    def __init__(
        self,
        recorder: Any,
        countdown_s: float = 3.0,
        duration_s: float | None = None,
        *,
        on_done: Callable[[], None] | None = None,
        on_event: Callable[[str, Any], None] | None = None,
        ending: Callable[[], bool] | None = None,
    ) -> None:
        if not countdown_s >= 0:
            raise ConfigError(f"--countdown {countdown_s}: must be >= 0 s")
        if duration_s is not None and not duration_s > 0:
            raise ConfigError(f"--duration {duration_s}: must be > 0 s")
        self.recorder = recorder
        self.recorder.stop()
        self.countdown_s = float(countdown_s)
        self.duration_s = duration_s
        self.on_done = on_done
        self.on_event = on_event
        self.ending = ending
        self.state = COUNTDOWN
        self.t_start: float | None = None
        self._t0: float | None = None
        self._announced: int | None = None
        self._stop = threading.Event()
        #: Half a tick: a tick that starts late (jitter) still counts for its nominal time.
        self._slack = 0.5 / float(getattr(recorder, "rate_hz", 50.0))

    def request_stop(self) -> None:
        self._stop.set()

    def _event(self, kind: str, value: Any) -> None:
        if self.on_event is not None:
            self.on_event(kind, value)

    def _finish(self) -> None:
        self.state = DONE
        self.recorder.stop()
        self._event("stopped", len(self.recorder))
        if self.on_done is not None:
            self.on_done()

    def send(self, cmd: JointCommand, t_arrival: float | None) -> None:
        if self.state == DONE:
            return
        t = float(cmd.t)
        if self._stop.is_set() or (self.ending is not None and self.ending()):
            self._finish()
            return
        if self.state == COUNTDOWN:
            if self._t0 is None:
                self._t0 = t
            left = self._t0 + self.countdown_s - t
            if left > self._slack:
                whole = int(-(-left // 1))  # ceil
                if whole != self._announced:
                    self._announced = whole
                    self._event(COUNTDOWN, whole)
                return
            self.state = RECORDING
            self.t_start = t
            self.recorder.start()
            self._event(RECORDING, self.duration_s)
        if self.duration_s is not None and t - self.t_start >= self.duration_s - self._slack:  # type: ignore[operator]
            self._finish()
            return
        self.recorder.send(cmd, t_arrival)

    def close(self) -> None:
        if self.state != DONE:
            self.state = DONE
            self.recorder.stop()


class RecordKeys(KeyboardCommands):
    """The run's keys, except that Enter and s stop the recording (they call ``on_stop``)."""

    on_stop: Callable[[], None] | None = None

    def _emit(self, text: str) -> None:
        if text in ("\n", "\r", "\r\n") or command_for_key(text) == "stop":
            if self.on_stop is not None:
                self.on_stop()
            return
        super()._emit(text)


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "record",
        help="interactive programming: record a motion from a live source",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_live_options(p)
    p.add_argument(
        "-o",
        "--output",
        required=True,
        metavar="OUT.npz",
        help="the motion file to write (.mcap or a name without an extension: a ROS 2 bag)",
    )
    p.add_argument("--keep-skeleton", action="store_true", help="keep the operator's skeleton in the motion file")
    p.add_argument("--duration", type=float, metavar="SEC", help="record SEC seconds (after the countdown)")
    p.add_argument(
        "--countdown",
        type=float,
        default=3.0,
        metavar="SEC",
        help="seconds before the recording starts (default 3)",
    )
    p.add_argument(
        "--sink",
        action="append",
        default=[],
        metavar="K",
        help="also drive a robot while recording (serial:..., sim, foxglove[:PORT], null; repeatable)",
    )
    p.add_argument("--voice", action="store_true", help="spoken commands too (needs kinemimic[voice])")
    p.add_argument("--json", action="store_true", help="print one JSON summary on stdout")
    p.set_defaults(func=run)


def _announce(kind: str, value: Any, interactive: bool) -> None:
    if kind == COUNTDOWN:
        print(f"recording in {value} ...", file=sys.stderr, flush=True)
    elif kind == RECORDING:
        how = [f"for {value:g} s"] if value is not None else []
        if interactive:
            how.append("Enter or s stops")
        print(f"recording ({'; '.join(how) or 'Ctrl-C stops'})", file=sys.stderr, flush=True)
    else:
        print(f"stopped: {value} frames", file=sys.stderr, flush=True)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from kinemimic.runtime import MonotonicClock, Runtime
    from kinemimic.sinks import MotionRecorder, close_all, sink_report
    from kinemimic.sources.live import parse_source

    out = Path(args.output)
    bag = out.suffix.lower() == ".mcap" or out.suffix == ""  # a ROS 2 bag (kinemimic.ros2)
    if out.suffix.lower() != ".npz" and not bag:
        raise ConfigError(f"-o {args.output}: the motion file must end in .npz (or .mcap, or a bag folder name)")
    if bag and out.suffix == "" and out.exists():
        raise ConfigError(f"-o {args.output}: exists already; a rosbag2 folder is not overwritten")
    if bag:
        from kinemimic.ros2.messages import typestore

        typestore()  # the ros extra is there before anything is recorded
    if out.is_dir():
        raise ConfigError(f"-o {args.output}: is a directory")
    if not args.countdown >= 0:
        raise ConfigError(f"--countdown {args.countdown}: must be >= 0 s")
    if args.duration is not None and not args.duration > 0:
        raise ConfigError(f"--duration {args.duration}: must be > 0 s")
    settings = runtime_settings(args)
    robot = load_robot(args)
    calibration = load_calibration(args, robot)
    pipeline = build_pipeline(args, robot)
    clock = MonotonicClock()
    source = parse_source(args.source, clock=clock)
    recorder = MotionRecorder(robot, settings.rate_hz, mode=pipeline.mode, source=args.source)
    if args.keep_skeleton or bag:
        from kinemimic.runtime.skeleton_tap import SkeletonKeeper

        recorder = SkeletonKeeper(recorder)
    sinks: list[Any] = []
    keys = voice = None
    started = False
    try:
        sinks = build_sinks(args.sink, robot, calibration, clock, pipeline.mode, args.source)
        from kinemimic.runtime.skeleton_tap import tap_skeletons

        rt = Runtime(tap_skeletons(pipeline, [recorder, *sinks]), source, [], clock=clock, settings=settings)
        keys = RecordKeys.for_stdin(rt.commands, on_command=lambda c: print(f"[{c}]", file=sys.stderr, flush=True))
        interactive = keys is not None
        gate = RecordingGate(
            recorder,
            args.countdown,
            args.duration,
            on_done=rt.stop,
            on_event=lambda k, v: _announce(k, v, interactive),
            ending=lambda: rt.status()["ending"] is not None,
        )
        rt.sinks = [gate, *sinks]
        if args.voice:
            voice = start_voice(rt.commands)
        if keys is not None:
            keys.on_stop = gate.request_stop
            keys.start()
        started = True
        announce_operator(rt)
        with stop_on_sigterm(gate.request_stop):
            result = rt.run()
    finally:
        for obj in (keys, voice):
            if obj is not None:
                obj.close()
        if not started:
            close_all(sinks)
            source.close()
    motion = recorder.motion()
    if motion is None:
        raise KinemimicError(
            f"nothing was recorded (the run ended by {result.reason} before the recording started); nothing written"
        )
    took = operator_summary(rt, gate.t_start or 0.0, (gate.t_start or 0.0) + motion.duration_s + 1.0 / motion.fps)
    code = check_operator(took, args.allow_empty)
    if code:
        print(f"kinemimic: {out} not written", file=sys.stderr)
    elif bag:
        from kinemimic.ros2 import write_bag

        write_bag(motion, robot, out)
    else:
        motion.save(out)
    sink_errors(sinks)
    reports = [sink_report(s) for s in sinks]
    summary = {
        "output": str(out),
        "frames": len(motion),
        "duration_s": round(motion.duration_s, 3),
        "fps": motion.fps,
        "robot": motion.robot,
        "mode": motion.mode,
        "reason": result.reason,
        **took,
        "written": not code,
        "sinks": reports,
    }
    if args.json:
        emit_json(summary)
    else:
        print(
            f"record: {len(motion)} frames ({motion.duration_s:.2f} s at {motion.fps:g} Hz) to {out}; "
            f"run ended by {result.reason}"
        )
        for line in describe_sinks(reports):
            print(line)
    return code
