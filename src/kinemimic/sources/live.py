"""Live skeleton sources: threads that deliver the bodies in view, frame by frame, with their arrival times.

A :class:`LiveSource` produces :class:`SourceFrame` values: every body of one sensor frame
(``list[Skeleton]``, each with its ``body_id``, camera frame of :mod:`kinemimic.skeleton`) and the time it
arrived, on the clock the source was given (the runtime's). Reading never blocks: :meth:`~LiveSource.get` pops
the oldest unread frame from a small bounded queue (when the consumer falls behind, the oldest frames are
dropped: latest wins), :meth:`~LiveSource.latest` peeks at the newest. The sources:

- ``file:PATH[?loop=1&format=F&speed=X]``: :class:`FileSource` replays any recording that
  :func:`kinemimic.sources.load` reads, in real time by its timestamps, optionally looping;
- :class:`ComposedSource`: several recordings played as one scene, one body each (ids 1, 2, ...), each shifted
  in the camera frame (the second 1.2 m along x by default), for multi-person tests and demos;
- ``udp:HOST:PORT``: :class:`~kinemimic.sources.network.UdpSource`, JSON frames (``docs/udp-schema.md``);
- ``video:PATH`` and ``camera:INDEX``: MediaPipe pose (:mod:`kinemimic.sources.camera`);
- :class:`ScriptedSource`: frames at scripted times on a (fake) clock, without a thread, for tests.

:func:`parse_source` turns a spec string into one of them.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from kinemimic import specs
from kinemimic.errors import ConfigError
from kinemimic.skeleton import NOT_TRACKED, Skeleton, SkeletonSequence
from kinemimic.sources.base import DEFAULT_QUEUE_FRAMES, LiveSource, SourceFrame, ThreadedSource
from kinemimic.timing import Clock

__all__ = [
    "ComposedSource",
    "FileSource",
    "LiveSource",
    "Scene",
    "ScenePlayer",
    "ScriptedSource",
    "SourceFrame",
    "ThreadedSource",
    "Track",
    "compose_scene",
    "parse_source",
]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Track:
    """One recording as one body of a scene: shown with ``body_id``, shifted by ``offset_m`` (3,) m in the
    camera frame, starting ``start_s`` s into the scene."""

    sequence: SkeletonSequence
    body_id: int = 1
    offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    start_s: float = 0.0


class Scene:
    """Several recordings in one view: :meth:`bodies_at` gives the bodies in view at scene time ``t`` s.

    Each track shows, at ``t``, its latest frame at or before ``t - start_s`` (on its own time axis, counted
    from its first row), while ``t`` lies within its span plus one frame interval; frames whose torso is not
    tracked (the leading all-zero rows of MSRC-12) are out of view, as a Kinect reports no body then. Tracked
    and inferred joints are shifted by the track's offset; not-tracked joints keep their (zero) positions.

    :attr:`times` (F,) s are the frame instants of the scene: the recording's own timestamps for one track,
    otherwise a regular grid at the first track's frame rate over the union of the spans.
    """

    def __init__(self, tracks: Sequence[Track]) -> None:
        if not tracks:
            raise ValueError("Scene needs at least one track")
        ids = [tr.body_id for tr in tracks]
        if len(set(ids)) != len(ids):
            raise ValueError(f"Scene: body ids must differ, got {ids}")
        self.tracks = tuple(tracks)
        self._t_rel = [np.asarray(tr.sequence.t - tr.sequence.t[0]) for tr in tracks]
        self._dt = [1.0 / tr.sequence.fps for tr in tracks]
        self._ok = [tr.sequence.tracked for tr in tracks]
        if len(tracks) == 1 and tracks[0].start_s == 0.0:
            self.times = self._t_rel[0].copy()
        else:
            end = max(tr.start_s + t[-1] for tr, t in zip(tracks, self._t_rel, strict=True))
            self.times = np.arange(0.0, end + 1e-9, self._dt[0])
        self.duration_s = float(self.times[-1]) if len(self.times) else 0.0
        #: The interval (s) between the last frame and the first of the next loop.
        self.loop_gap_s = self._dt[0]

    def bodies_at(self, t: float, t_label: float | None = None) -> list[Skeleton]:
        """The bodies in view at scene time ``t`` s; their ``t`` is ``t_label`` (default ``t``)."""
        out = []
        for k, tr in enumerate(self.tracks):
            local = t - tr.start_s
            t_rel = self._t_rel[k]
            if local < -1e-9 or local > t_rel[-1] + self._dt[k]:
                continue
            i = int(np.searchsorted(t_rel, local + 1e-9, side="right")) - 1
            if i < 0 or not self._ok[k][i]:
                continue
            seq = tr.sequence
            p = seq.positions[i]
            st = seq.state[i]
            if any(tr.offset_m):
                p = np.where((st > NOT_TRACKED)[:, None], p + np.asarray(tr.offset_m), p)
            out.append(Skeleton(t if t_label is None else t_label, p, st, tr.body_id))
        return out


class ScenePlayer(ThreadedSource):
    """Plays a :class:`Scene` in real time on its clock: frame ``i`` is published at ``start + times[i] /
    speed``; with ``loop`` it starts over after ``loop_gap_s``, forever. The skeletons' ``t`` is the playback
    time (s since the start, increasing across loops)."""

    name = "scene"

    def __init__(
        self,
        scene: Scene,
        *,
        loop: bool = False,
        speed: float = 1.0,
        clock: Clock | None = None,
        queue_frames: int = DEFAULT_QUEUE_FRAMES,
    ) -> None:
        super().__init__(clock, queue_frames)
        if not (speed > 0 and math.isfinite(speed)):
            raise ValueError(f"speed must be a positive number, got {speed}")
        self.scene = scene
        self.loop = bool(loop)
        self.speed = float(speed)
        self.loops_done = 0

    def _produce(self) -> None:
        t_start = self.clock.now()
        offset = 0.0
        period = self.scene.duration_s + self.scene.loop_gap_s
        while not self.stopping:
            for tau in self.scene.times:
                t_play = (offset + float(tau)) / self.speed
                if not self._wait_until(t_start + t_play):
                    return
                self._publish(self.scene.bodies_at(float(tau), t_label=t_play))
            self.loops_done += 1
            if not self.loop:
                return
            offset += period


class FileSource(ScenePlayer):
    """Replays one recording (any format :func:`kinemimic.sources.load` reads) as body ``body_id``.

    The file is read when the source is made, so a bad path or format fails at once
    (:class:`~kinemimic.errors.InputFormatError`), not later in the thread.
    """

    name = "file"

    def __init__(
        self,
        path: str | Path | SkeletonSequence,
        *,
        format: str | None = None,
        loop: bool = False,
        speed: float = 1.0,
        body_id: int = 1,
        clock: Clock | None = None,
        queue_frames: int = DEFAULT_QUEUE_FRAMES,
    ) -> None:
        if isinstance(path, SkeletonSequence):
            seq = path
            self.path: str = str(seq.source.get("path", "<sequence>"))
        else:
            from kinemimic.sources import load

            seq = load(path, format)
            self.path = str(path)
        if len(seq) == 0:
            raise ValueError(f"{self.path}: the recording has no frames")
        super().__init__(Scene([Track(seq, body_id)]), loop=loop, speed=speed, clock=clock, queue_frames=queue_frames)


class ComposedSource(ScenePlayer):
    """Several recordings played together as one scene, one body each.

    ``sequences`` (recordings or paths); ``body_ids`` default 1, 2, ...; ``offsets_m`` default
    ``(0, 0, 0)``, ``(1.2, 0, 0)``, ``(2.4, 0, 0)``... m in the camera frame (side by side along x);
    ``starts_s`` default all 0 s.
    """

    name = "composed"

    def __init__(
        self,
        sequences: Sequence[SkeletonSequence | str | Path],
        *,
        body_ids: Sequence[int] | None = None,
        offsets_m: Sequence[tuple[float, float, float]] | None = None,
        starts_s: Sequence[float] | None = None,
        loop: bool = False,
        speed: float = 1.0,
        clock: Clock | None = None,
        queue_frames: int = DEFAULT_QUEUE_FRAMES,
    ) -> None:
        super().__init__(
            compose_scene(sequences, body_ids=body_ids, offsets_m=offsets_m, starts_s=starts_s),
            loop=loop,
            speed=speed,
            clock=clock,
            queue_frames=queue_frames,
        )


def compose_scene(
    sequences: Sequence[SkeletonSequence | str | Path],
    *,
    body_ids: Sequence[int] | None = None,
    offsets_m: Sequence[tuple[float, float, float]] | None = None,
    starts_s: Sequence[float] | None = None,
    spacing_m: float = 1.2,
) -> Scene:
    """A :class:`Scene` of ``sequences`` side by side (see :class:`ComposedSource` for the defaults)."""
    seqs: list[SkeletonSequence] = []
    for s in sequences:
        if isinstance(s, SkeletonSequence):
            seqs.append(s)
        else:
            from kinemimic.sources import load

            seqs.append(load(s))
    n = len(seqs)
    ids = list(body_ids) if body_ids is not None else list(range(1, n + 1))
    offs = list(offsets_m) if offsets_m is not None else [(spacing_m * k, 0.0, 0.0) for k in range(n)]
    starts = list(starts_s) if starts_s is not None else [0.0] * n
    if not (len(ids) == len(offs) == len(starts) == n):
        raise ValueError("compose_scene: body_ids, offsets_m and starts_s need one entry per sequence")
    return Scene(
        [
            Track(seq, int(b), tuple(float(x) for x in o), float(s0))  # type: ignore[arg-type]
            for seq, b, o, s0 in zip(seqs, ids, offs, starts, strict=True)
        ]
    )


class ScriptedSource:
    """A source without a thread, for tests: ``frames`` are ``(t_arrival, bodies)`` pairs in time order, and
    :meth:`get` returns each once the ``clock`` has reached its time. ``done`` when all were read."""

    name = "scripted"

    def __init__(self, frames: Iterable[tuple[float, Sequence[Skeleton]]], clock: Clock) -> None:
        self._frames = [SourceFrame(tuple(b), float(t), i) for i, (t, b) in enumerate(frames)]
        if any(b.t_arrival < a.t_arrival for a, b in zip(self._frames, self._frames[1:], strict=False)):
            raise ValueError("ScriptedSource: frames must be in time order")
        self.clock = clock
        self._next = 0
        self._latest: SourceFrame | None = None
        self.started = False
        self.closed = False

    def start(self) -> None:
        self.started = True

    def get(self) -> SourceFrame | None:
        if self._next < len(self._frames) and self._frames[self._next].t_arrival <= self.clock.now():
            f = self._frames[self._next]
            self._next += 1
            self._latest = f
            return f
        return None

    def latest(self) -> SourceFrame | None:
        return self._latest

    def close(self) -> None:
        self.closed = True

    @property
    def done(self) -> bool:
        return self._next >= len(self._frames)

    def stats(self) -> dict[str, Any]:
        return {"kind": self.name, "frames": self._next, "dropped": 0, "errors": {}, "failed": None}


# ------------------------------------------------------------------------------------------------------------
# Spec strings.

KINDS = ("file", "video", "camera", "udp")
_OPTIONS = {
    "file": ("loop", "format", "speed"),
    "video": ("loop", "model", "num_poses", "realtime", "fov_deg", "max_side"),
    "camera": ("model", "num_poses", "fov_deg", "width", "height", "max_side"),
    "udp": ("max_bytes",),
}


def _bool(spec: str, key: str, value: str) -> bool:
    return specs.flag("source", spec, key, value)


def _number(spec: str, key: str, value: str, kind: type = float, positive: bool = True) -> Any:
    return specs.number("source", spec, key, value, kind, positive=positive)


def split_spec(spec: str) -> tuple[str, str, dict[str, str]]:
    """``"kind:target?k=v&k2=v2"`` → ``(kind, target, {k: v})``; ConfigError (naming the spec) when
    malformed."""
    kind, sep, rest = spec.partition(":")
    kind = kind.strip().lower()
    if not sep or kind not in KINDS:
        raise ConfigError(
            f"source {spec!r}: expected KIND:TARGET with KIND one of {', '.join(k + ':' for k in KINDS)}"
            " (e.g. file:rec.csv, camera:0, video:clip.mp4, udp:127.0.0.1:5005)"
        )
    target, _, query = rest.partition("?")
    options = specs.options("source", spec, kind, query, _OPTIONS[kind])
    return kind, target, options


def parse_source(spec: str, *, clock: Clock | None = None) -> LiveSource:
    """A live source from its spec: ``file:PATH[?loop=1&format=F&speed=X]``,
    ``video:PATH[?model=M&num_poses=N&loop=1&realtime=0&fov_deg=D&max_side=PX]``,
    ``camera:INDEX[?model=M&num_poses=N&max_side=PX]``,
    ``udp:[HOST:]PORT[?max_bytes=B]`` (HOST defaults to 127.0.0.1).

    A malformed spec raises a one-line :class:`ConfigError` naming it; a file that cannot be read raises
    :class:`~kinemimic.errors.InputFormatError`; a missing extra :class:`~kinemimic.errors.MissingExtraError`.
    The source is not started.
    """
    kind, target, opt = split_spec(spec)
    if not target:
        raise ConfigError(f"source {spec!r}: {kind}: needs a target (a path, an index or HOST:PORT)")
    if kind == "file":
        return FileSource(
            target,
            format=opt.get("format") or None,
            loop=_bool(spec, "loop", opt.get("loop", "0")),
            speed=_number(spec, "speed", opt.get("speed", "1")),
            clock=clock,
        )
    if kind == "udp":
        from kinemimic.sources.network import MAX_DATAGRAM_BYTES, UdpSource, parse_udp_address

        host, port = parse_udp_address(target, spec)
        max_bytes = _number(spec, "max_bytes", opt.get("max_bytes", str(MAX_DATAGRAM_BYTES)), int)
        return UdpSource(host, port, max_bytes=max_bytes, clock=clock)
    from kinemimic.sources import camera

    num_poses = _number(spec, "num_poses", opt.get("num_poses", "2"), int)
    fov = _number(spec, "fov_deg", opt.get("fov_deg", str(camera.DEFAULT_FOV_DEG)))
    max_side = _number(spec, "max_side", opt["max_side"], int) if "max_side" in opt else None
    if kind == "video":
        return camera.VideoSource(
            target,
            model=opt.get("model"),
            num_poses=num_poses,
            loop=_bool(spec, "loop", opt.get("loop", "0")),
            realtime=_bool(spec, "realtime", opt.get("realtime", "1")),
            fov_deg=fov,
            max_side=camera.DEFAULT_MAX_SIDE if max_side is None else max_side,
            clock=clock,
        )
    try:
        index = int(target)
    except ValueError:
        raise ConfigError(f"source {spec!r}: camera: needs a device index (0, 1, ...), got {target!r}") from None
    size = None
    if "width" in opt or "height" in opt:
        size = (
            _number(spec, "width", opt.get("width", "640"), int),
            _number(spec, "height", opt.get("height", "480"), int),
        )
    return camera.CameraSource(
        index, model=opt.get("model"), num_poses=num_poses, fov_deg=fov, size=size, max_side=max_side, clock=clock
    )
