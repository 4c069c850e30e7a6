"""The studio's live parts: imitation from a source (the 50 Hz :class:`~kinemimic.runtime.Runtime` in a thread,
with a take recorded on demand) and playback of a motion on sinks (:class:`~kinemimic.commands.play.MotionPlayer`
in a thread, stopped by a ramp to the safe pose, and stopped when a sink fails).

Sources: whatever ``kinemimic run`` takes (``file:``, ``video:``, ``camera:``, ``udp:``) and ``choreography``
(the built-in one, in real time).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from kinemimic.errors import KinemimicError
from kinemimic.motion import JointCommand, Motion
from kinemimic.robot import RobotModel
from kinemimic.skeleton import SkeletonSequence

FloatArray = NDArray[np.float64]

CHOREOGRAPHY = "choreography"


def make_source(spec: str, clock: Any) -> Any:
    """A live source from ``spec`` (:func:`kinemimic.sources.live.parse_source`'s, or ``choreography``). A
    camera or video source gets a :class:`FrameTap` on its pose estimator (``source.estimator``)."""
    from kinemimic.sources.live import FileSource, parse_source

    if spec.strip().lower() == CHOREOGRAPHY:
        from kinemimic.sources.choreography import choreography

        return FileSource(choreography(), clock=clock)
    source = parse_source(spec, clock=clock)
    if getattr(source, "estimator", None) is not None:
        source.estimator = FrameTap(source.estimator)
    return source


class FrameTap:
    """Stands in for a camera source's pose estimator: keeps the last RGB frame (H, W, 3) and the skeletons
    found in it (:attr:`frame`, :attr:`bodies`, :attr:`count`), and passes everything else through."""

    def __init__(self, estimator: Any) -> None:
        self.estimator = estimator
        self.frame: NDArray[np.uint8] | None = None
        self.bodies: list[Any] = []
        self.count = 0

    def detect_video(self, rgb: NDArray[np.uint8], t: float) -> list[Any]:
        bodies = self.estimator.detect_video(rgb, t)
        self.frame, self.bodies = rgb, list(bodies)
        self.count += 1
        return bodies

    def __getattr__(self, name: str) -> Any:
        return getattr(self.estimator, name)


#: Kinect camera frame (x to the sensor's left, y up, z away) to the image camera's (x right, y down, z away).
KINECT_TO_IMAGE = np.array([-1.0, -1.0, 1.0])


def frame_with_landmarks(
    frame: NDArray[np.uint8], bodies: list[Any], fov_deg: float, max_width: int = 320
) -> NDArray[np.uint8]:
    """``frame`` scaled to at most ``max_width`` px wide with each body's skeleton drawn on it: the joints
    (camera frame) projected by a pinhole of horizontal field of view ``fov_deg``, as the source assumed."""
    import math

    from PIL import Image, ImageDraw

    from kinemimic.skeleton import BONES, NOT_TRACKED

    h, w = frame.shape[:2]
    s = min(1.0, max_width / w)
    img = Image.fromarray(np.ascontiguousarray(frame)).resize((max(1, int(w * s)), max(1, int(h * s))))
    draw = ImageDraw.Draw(img)
    f = 0.5 * w / math.tan(math.radians(fov_deg) / 2.0)
    for body in bodies:
        p = np.asarray(body.positions) * KINECT_TO_IMAGE
        z = np.where(p[:, 2] > 1e-3, p[:, 2], np.nan)
        uv = np.stack([0.5 * w + f * p[:, 0] / z, 0.5 * h + f * p[:, 1] / z], axis=1) * s
        ok = (np.asarray(body.state) > NOT_TRACKED) & np.isfinite(uv).all(axis=1)
        for a, b in BONES:
            if ok[a] and ok[b]:
                draw.line([tuple(uv[a]), tuple(uv[b])], fill=(40, 220, 90), width=2)
        for j in np.flatnonzero(ok):
            x, y = uv[j]
            draw.ellipse([x - 2, y - 2, x + 2, y + 2], fill=(230, 60, 40))
    return np.asarray(img)


@dataclass
class LiveState:
    """What the page shows while imitating: the last command, the operator's skeleton, the loop's state."""

    q: FloatArray | None = None
    support: str = "double"
    stability: int = 0
    skeleton: FloatArray | None = None
    skeleton_state: NDArray[np.int8] | None = None
    control: str = ""
    mode: str = "show"
    running: bool = False
    recording: bool = False
    frames_recorded: int = 0
    #: camera and video sources: the last frame (H, W, 3) RGB, the skeletons found in it, a frame counter
    frame: NDArray[np.uint8] | None = None
    frame_bodies: list[Any] = field(default_factory=list)
    frame_count: int = 0
    fov_deg: float = 0.0
    ended: str | None = None
    error: str | None = None


class _Tap:
    """A sink that keeps the latest command and, while recording, the source's skeleton at each tick."""

    def __init__(self, session: LiveSession) -> None:
        self.session = session

    def send(self, cmd: JointCommand, t_arrival: float | None) -> None:
        self.session._on_command(cmd)

    def close(self) -> None:
        pass


class LiveSession:
    """Imitation of ``source_spec`` by ``robot`` through the whole pipeline, to ``sink_specs`` too.

    :meth:`start` runs the loop in a thread; :meth:`command` sends a runtime command id (``start``, ``stop``,
    ``show_mode``, ``mirror_mode``, ``switch_operator``); :meth:`record` / :meth:`stop_recording` cut a take
    (:meth:`stop_recording` returns the motion and the skeleton sequence it came from); :meth:`stop` ramps to
    the safe pose and ends the run. ``on_update(state)`` is called from the loop's thread at most
    ``ui_rate_hz`` times a second.
    """

    def __init__(
        self,
        robot: RobotModel,
        source_spec: str,
        sink_specs: tuple[str, ...] = (),
        *,
        mode: str = "show",
        on_update: Callable[[LiveState], None] | None = None,
        ui_rate_hz: float = 20.0,
    ) -> None:
        self.robot = robot
        self.source_spec = source_spec
        self.sink_specs = tuple(sink_specs)
        self.mode = mode
        self.on_update = on_update
        self.ui_period_s = 1.0 / ui_rate_hz
        self.state = LiveState(mode=mode)
        self._lock = threading.Lock()
        self._rt: Any = None
        self._thread: threading.Thread | None = None
        self._recorder: Any = None
        self._skel_t: list[float] = []
        self._skel_p: list[FloatArray] = []
        self._skel_s: list[NDArray[np.int8]] = []
        self._last_ui = 0.0

    def start(self) -> None:
        """Build the pipeline, source and sinks (errors raise here, one line) and start the loop."""
        from kinemimic.pipeline import Pipeline, PipelineSettings
        from kinemimic.runtime import MonotonicClock, OperatorSettings, Runtime, RuntimeSettings
        from kinemimic.sinks import MotionRecorder, close_all, parse_sinks

        clock = MonotonicClock()
        source = make_source(self.source_spec, clock)
        pipeline = Pipeline(self.robot, PipelineSettings().with_mode(self.mode))
        pipeline.warm_up()
        self._recorder = MotionRecorder(self.robot, mode=self.mode, source=self.source_spec, recording=False)
        sinks = parse_sinks(self.sink_specs, self.robot, None, clock, self.mode, self.source_spec)
        try:
            settings = RuntimeSettings(operator=OperatorSettings(policy="first"))
            self._rt = Runtime(pipeline, source, [_Tap(self), self._recorder, *sinks], clock=clock, settings=settings)
        except BaseException:
            close_all(sinks)
            source.close()
            raise
        self.state = LiveState(mode=self.mode, running=True)
        self._thread = threading.Thread(target=self._main, name="studio-live", daemon=True)
        self._thread.start()

    def _main(self) -> None:
        try:
            result = self._rt.run()
            self.state.ended = result.reason
        except Exception as exc:  # shown on the page
            self.state.error = f"{type(exc).__name__}: {exc}"
            self.state.ended = "error"
        finally:
            self.state.running = False
            self._notify(force=True)

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def command(self, command: str) -> None:
        if self._rt is not None:
            self._rt.command(command)
            if command in ("show_mode", "mirror_mode"):
                self.mode = "mirror" if command == "mirror_mode" else "show"
                if self._recorder is not None:
                    self._recorder.mode = self.mode

    def record(self) -> None:
        """Start a take (the commands and the skeletons from now on)."""
        with self._lock:
            self._skel_t, self._skel_p, self._skel_s = [], [], []
        self._recorder = self._fresh_recorder()
        self.state.recording = True
        self.state.frames_recorded = 0

    def _fresh_recorder(self) -> Any:
        """Swap in an empty recorder in the runtime's sink list (a take starts from nothing)."""
        from kinemimic.sinks import MotionRecorder

        new = MotionRecorder(self.robot, mode=self.mode, source=self.source_spec, recording=True)
        if self._rt is not None:
            sinks = self._rt.sinks
            for i, s in enumerate(sinks):
                if s is self._recorder:
                    sinks[i] = new
        return new

    def stop_recording(self) -> tuple[Motion | None, SkeletonSequence | None]:
        """End the take: its motion and the operator's skeletons over it (None when nothing came)."""
        self._recorder.stop()
        self.state.recording = False
        motion = self._recorder.motion()
        with self._lock:
            t, p, s = self._skel_t, self._skel_p, self._skel_s
            self._skel_t, self._skel_p, self._skel_s = [], [], []
        seq = None
        if len(t) >= 1:
            t_arr = np.asarray(t) - t[0]
            keep = np.concatenate([[True], np.diff(t_arr) > 0])
            seq = SkeletonSequence(
                t_arr[keep],
                np.asarray(p)[keep],
                np.asarray(s)[keep],
                {"format": "studio", "path": self.source_spec, "fps": 50.0},
            )
        return motion, seq

    def stop(self, timeout_s: float = 10.0) -> None:
        """Ramp to the safe pose and end the run (blocks until it has)."""
        if self._rt is not None:
            self._rt.stop()
        if self._thread is not None:
            self._thread.join(timeout_s)

    def _on_command(self, cmd: JointCommand) -> None:
        st = self.state
        st.q = np.asarray(cmd.q, np.float64)
        st.support = cmd.support
        st.stability = int(cmd.stability)
        frame = self._rt.source.latest() if self._rt is not None else None
        if frame is not None and frame.bodies:
            op = self._rt.operator_id
            body = next((b for b in frame.bodies if b.body_id == op), frame.bodies[0])
            st.skeleton = np.asarray(body.positions)
            st.skeleton_state = np.asarray(body.state)
            if st.recording:
                with self._lock:
                    self._skel_t.append(float(cmd.t))
                    self._skel_p.append(st.skeleton)
                    self._skel_s.append(st.skeleton_state)
        tap = getattr(self._rt.source, "estimator", None) if self._rt is not None else None
        if isinstance(tap, FrameTap) and tap.count != st.frame_count:
            st.frame, st.frame_bodies, st.frame_count = tap.frame, tap.bodies, tap.count
            st.fov_deg = float(getattr(tap, "fov_deg", 60.0))
        if st.recording:
            st.frames_recorded = len(self._recorder)
        status = self._rt.status() if self._rt is not None else {}
        st.control = str(status.get("control", ""))
        st.mode = str(status.get("mode") or st.mode)
        self._notify()

    def _notify(self, force: bool = False) -> None:
        now = time.monotonic()
        if self.on_update is None or (not force and now - self._last_ui < self.ui_period_s):
            return
        self._last_ui = now
        try:
            self.on_update(self.state)
        except Exception:  # a page that went away must not break the loop
            pass


@dataclass
class PlayState:
    running: bool = False
    reason: str | None = None
    error: str | None = None
    t: float = 0.0
    q: FloatArray | None = None
    sinks: list[str] = field(default_factory=list)


class _GuardSink:
    """Forwards to ``sink``; the first failure (an exception, or a serial link that was up and dropped) is
    reported to ``on_fail(message)`` and the sink is not written again."""

    def __init__(self, sink: Any, spec: str, on_fail: Callable[[str], None]) -> None:
        self.sink = sink
        self.spec = spec
        self.on_fail = on_fail
        self.failed = False
        self._was_connected = False

    def send(self, cmd: JointCommand, t_arrival: float | None) -> None:
        if self.failed:
            return
        try:
            self.sink.send(cmd, t_arrival)
        except Exception as exc:
            self.failed = True
            self.on_fail(f"sink {self.spec}: {exc}")
            return
        connected = getattr(self.sink, "connected", None)
        if connected is True:
            self._was_connected = True
        elif connected is False and self._was_connected:
            self.failed = True
            link = getattr(self.sink, "link", None)
            err = link.stats().last_error if link is not None else None
            self.on_fail(f"sink {self.spec}: the link dropped ({err or 'disconnected'})")

    def close(self) -> None:
        self.sink.close()


class PlaySession:
    """``motion`` played on ``sink_specs`` at 50 Hz from and back to the safe pose, in a thread.

    :meth:`stop` ramps to the safe pose. A sink that fails mid-play stops the play (the others ramp to the safe
    pose) and the failure is in :attr:`state` ``.error``. ``on_update(state)`` follows each tick (at most
    ``ui_rate_hz``)."""

    def __init__(
        self,
        motion: Motion,
        robot: RobotModel,
        sink_specs: tuple[str, ...],
        *,
        speed: float = 1.0,
        on_update: Callable[[PlayState], None] | None = None,
        ui_rate_hz: float = 20.0,
    ) -> None:
        self.motion = motion
        self.robot = robot
        self.sink_specs = tuple(sink_specs)
        self.speed = speed
        self.on_update = on_update
        self.ui_period_s = 1.0 / ui_rate_hz
        self.state = PlayState(sinks=list(sink_specs))
        self._player: Any = None
        self._thread: threading.Thread | None = None
        self._last_ui = 0.0

    def start(self) -> None:
        from kinemimic.runtime import MonotonicClock
        from kinemimic.runtime.player import MotionPlayer
        from kinemimic.sinks import parse_sinks

        if not self.sink_specs:
            raise KinemimicError("no sink to play on")
        clock = MonotonicClock()
        sinks = parse_sinks(self.sink_specs, self.robot, None, clock, self.motion.mode, "studio")
        guarded = [_GuardSink(s, spec, self._fail) for s, spec in zip(sinks, self.sink_specs, strict=True)]
        self._player = MotionPlayer(self.motion, self.robot, [*guarded, _PlayTap(self)], clock=clock, speed=self.speed)
        self.state.running = True
        self._thread = threading.Thread(target=self._main, name="studio-play", daemon=True)
        self._thread.start()

    def _fail(self, message: str) -> None:
        if self.state.error is None:
            self.state.error = message
        if self._player is not None:
            self._player.stop()

    def _main(self) -> None:
        try:
            result = self._player.run()
            self.state.reason = "sink failed" if self.state.error else result.reason
        except Exception as exc:
            self.state.error = self.state.error or f"{type(exc).__name__}: {exc}"
            self.state.reason = "error"
        finally:
            self.state.running = False
            self._notify(force=True)

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def stop(self, wait_s: float = 0.0) -> None:
        if self._player is not None:
            self._player.stop()
        if wait_s and self._thread is not None:
            self._thread.join(wait_s)

    def _notify(self, force: bool = False) -> None:
        now = time.monotonic()
        if self.on_update is None or (not force and now - self._last_ui < self.ui_period_s):
            return
        self._last_ui = now
        try:
            self.on_update(self.state)
        except Exception:
            pass


class _PlayTap:
    def __init__(self, session: PlaySession) -> None:
        self.session = session

    t0: float | None = None

    def send(self, cmd: JointCommand, t_arrival: float | None) -> None:
        if self.t0 is None:
            self.t0 = float(cmd.t)
        self.session.state.q = np.asarray(cmd.q, np.float64)
        self.session.state.t = float(cmd.t) - self.t0
        self.session._notify()

    def close(self) -> None:
        pass
