"""Video files as recordings: every frame through the pose model, the operator picked, one skeleton a frame.

:func:`read_video` reads ``.mp4``, ``.avi``, ``.webm``, ``.mov``, ``.mkv`` and ``.m4v`` files with OpenCV,
runs MediaPipe pose on every frame (no real-time pacing: as fast as the model allows), chooses the operator
among the people seen with the live loop's rule (:class:`kinemimic.sources.operator.OperatorSelector`,
``policy="auto"`` by default: a person alone in view takes control after a short settling time, of several
the one who raises a hand), and returns the operator's skeleton per frame as a
:class:`~kinemimic.skeleton.SkeletonSequence` (frames without an operator are not tracked). Its ``source``
metadata say how the pose stage went: ``frames``, ``pose_fps`` (frames a second over the whole read),
``pose_ms`` (p50/p99/max per frame), ``people`` (most in one frame) and ``operator`` (seconds with one,
changes, ids, events). :func:`kinemimic.sources.load` uses it for these file names.
"""

from __future__ import annotations

import dataclasses
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from kinemimic.errors import ConfigError, InputFormatError, MissingExtraError
from kinemimic.skeleton import N_JOINTS, NOT_TRACKED, SkeletonSequence
from kinemimic.sources.camera import DEFAULT_MAX_SIDE

__all__ = ["DEFAULT_MAX_SIDE", "VIDEO_SUFFIXES", "is_video", "read_video"]

VIDEO_SUFFIXES = (".mp4", ".avi", ".webm", ".mov", ".mkv", ".m4v")


def _summary_ms(values_s: list[float]) -> dict[str, Any]:
    a = np.asarray(values_s, dtype=np.float64)
    if a.size == 0:
        return {"n": 0, "p50": None, "p99": None, "max": None}
    p50, p99 = np.percentile(a, [50.0, 99.0]) * 1e3
    return {
        "n": int(a.size),
        "p50": round(float(p50), 2),
        "p99": round(float(p99), 2),
        "max": round(float(a.max()) * 1e3, 2),
    }


def is_video(path: str | os.PathLike[str]) -> bool:
    """True when ``path`` is named as a video file (:data:`VIDEO_SUFFIXES`)."""
    return Path(path).suffix.lower() in VIDEO_SUFFIXES


def read_video(
    path: str | os.PathLike[str],
    *,
    model: str | None = None,
    num_poses: int = 2,
    max_side: int | None = DEFAULT_MAX_SIDE,
    fov_deg: float | None = None,
    operator: Any = None,
    every: int = 1,
    end_s: float | None = None,
    keep_bodies: bool = False,
) -> SkeletonSequence:
    """The operator's skeletons in the video ``path``, one per frame processed (see the module docstring).

    ``model`` the pose model (:func:`kinemimic.sources.camera.resolve_model`), ``num_poses`` people at most,
    ``operator`` :class:`~kinemimic.sources.operator.OperatorSettings` (default ``policy="auto"``); ``every``
    processes every n-th frame only and ``end_s`` stops at that time in the video (both for quick looks:
    the defaults process the whole file); ``keep_bodies`` keeps everyone seen in ``source["bodies"]`` (a
    tuple of skeletons per frame, with their ids). InputFormatError when the file cannot be read as a video or has no
    frames; when nobody ever becomes the operator the sequence has no tracked frame.
    """
    from kinemimic.sources import camera
    from kinemimic.sources.operator import OperatorSelector, OperatorSettings, operator_time

    if every < 1:
        raise ConfigError(f"every={every}: must be at least 1")
    path = Path(path)
    if not path.is_file():
        raise InputFormatError(path, None, "no such video file")
    try:
        import cv2
    except ImportError:
        raise MissingExtraError("opencv-python (cv2)", "camera") from None
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise InputFormatError(path, None, "cannot open as a video")
    try:
        fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
        fps = fps if 1.0 <= fps <= 1000.0 else 30.0
        est = camera.PoseEstimator(
            model,
            mode="video",
            num_poses=num_poses,
            fov_deg=camera.DEFAULT_FOV_DEG if fov_deg is None else fov_deg,
            max_side=max_side,
        )
        selector = OperatorSelector(operator or OperatorSettings(policy="auto"))
        ts: list[float] = []
        pos: list[np.ndarray] = []
        state: list[np.ndarray] = []
        pose_s: list[float] = []
        people = 0
        seen: list[tuple[Any, ...]] = []
        i = 0
        t_wall = time.perf_counter()
        try:
            while True:
                ok, bgr = cap.read()
                if not ok:
                    break
                t = i / fps
                i += 1
                if end_s is not None and t > end_s:
                    break
                if (i - 1) % every:
                    continue
                t0 = time.perf_counter()
                bodies = est.detect_video(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), t)
                pose_s.append(time.perf_counter() - t0)
                people = max(people, len(bodies))
                if keep_bodies:
                    seen.append(tuple(bodies))
                op = selector.update(bodies, t)
                ts.append(t)
                if op is None:
                    pos.append(np.zeros((N_JOINTS, 3)))
                    state.append(np.full(N_JOINTS, NOT_TRACKED, np.int8))
                else:
                    pos.append(op.positions)
                    state.append(op.state)
        finally:
            est.close()
        wall = time.perf_counter() - t_wall
    finally:
        cap.release()
    if not ts:
        raise InputFormatError(path, None, "the video has no frames")
    took = operator_time(selector.history, ts[0], ts[-1] + every / fps)
    source: dict[str, Any] = {
        "path": str(path),
        "format": "video",
        "fps": fps / every,
        "frames": len(ts),
        "pose_fps": round(len(ts) / wall, 2) if wall > 0 else None,
        "pose_ms": _summary_ms(pose_s),
        "people": people,
        "max_side": max_side,
        "operator": {
            "seconds": round(took.seconds, 3),
            "changes": took.changes,
            "ids": list(took.ids),
            "events": [dataclasses.asdict(e) for e in selector.events],
        },
    }
    if keep_bodies:
        source["bodies"] = seen
    body = took.ids[0] if took.ids else 0
    return SkeletonSequence(np.asarray(ts), np.asarray(pos), np.asarray(state), source, body)
