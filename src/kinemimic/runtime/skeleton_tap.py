"""The skeletons behind the commands, for sinks and recorders that want them too.

:func:`tap_skeletons` wraps a pipeline so that every skeleton it steps on is handed to the consumers that
have an ``on_skeleton(skeleton)`` method (the Foxglove sink, :class:`SkeletonKeeper`), on the loop's thread,
before the command it makes is sent. :class:`SkeletonKeeper` wraps a
:class:`~kinemimic.sinks.MotionRecorder` so that its motion keeps, for each recorded command, the latest
skeleton stepped on (``Motion.skeleton``, ``skeleton_state``).
"""

from __future__ import annotations

import dataclasses
import threading
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from kinemimic.motion import JointCommand, Motion
from kinemimic.skeleton import N_JOINTS, Skeleton


class SkeletonTap:
    """A pipeline whose ``step(skeleton)`` also calls ``listeners`` with the skeleton; everything else is
    the wrapped pipeline's (``mode`` switches reach it)."""

    def __init__(self, pipeline: Any, listeners: Sequence[Callable[[Skeleton], None]]) -> None:
        object.__setattr__(self, "pipeline", pipeline)
        object.__setattr__(self, "listeners", tuple(listeners))

    def step(self, skeleton: Skeleton, *args: Any, **kwargs: Any) -> JointCommand:
        for listen in self.listeners:
            listen(skeleton)
        return self.pipeline.step(skeleton, *args, **kwargs)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.pipeline, name)

    def __setattr__(self, name: str, value: Any) -> None:
        setattr(self.pipeline, name, value)


def tap_skeletons(pipeline: Any, consumers: Sequence[Any]) -> Any:
    """``pipeline`` wrapped in a :class:`SkeletonTap` for the ``consumers`` with ``on_skeleton``, or itself
    when none has."""
    listeners = [c.on_skeleton for c in consumers if callable(getattr(c, "on_skeleton", None))]
    return SkeletonTap(pipeline, listeners) if listeners else pipeline


class SkeletonKeeper:
    """A recorder (``send``, ``start``, ``stop``, ``motion()``, ``len``) that also keeps, for each command it
    kept, the latest skeleton given to :meth:`on_skeleton` (positions (20, 3) m camera frame and states;
    none yet: zeros, not tracked)."""

    def __init__(self, recorder: Any) -> None:
        self.recorder = recorder
        self._lock = threading.Lock()
        self._latest: tuple[np.ndarray, np.ndarray] = (np.zeros((N_JOINTS, 3)), np.zeros(N_JOINTS, np.int8))
        self._kept: list[tuple[np.ndarray, np.ndarray]] = []

    def on_skeleton(self, skeleton: Skeleton) -> None:
        self._latest = (np.asarray(skeleton.positions), np.asarray(skeleton.state))

    def send(self, cmd: JointCommand, t_arrival: float | None) -> None:
        with self._lock:
            before = len(self.recorder)
            self.recorder.send(cmd, t_arrival)
            if len(self.recorder) > before:
                self._kept.append(self._latest)

    def motion(self) -> Motion | None:
        with self._lock:
            m = self.recorder.motion()
            if m is None or len(self._kept) != len(m):
                return m
            P = np.array([p for p, _ in self._kept])
            S = np.array([s for _, s in self._kept], np.int8)
        return dataclasses.replace(m, skeleton=P, skeleton_state=S)

    def __len__(self) -> int:
        return len(self.recorder)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.recorder, name)
