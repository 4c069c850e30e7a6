"""What a live source is: :class:`LiveSource` produces :class:`SourceFrame` values, every body of one sensor
frame with the time it arrived on the source's clock; :class:`ThreadedSource` is the base of the sources that
read in their own thread, behind a small bounded latest-wins queue (reading never blocks).
"""

from __future__ import annotations

import queue
import threading
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

from kinemimic.skeleton import Skeleton
from kinemimic.timing import Clock, MonotonicClock

__all__ = ["DEFAULT_QUEUE_FRAMES", "LiveSource", "SourceFrame", "ThreadedSource"]


#: Default capacity of a source's frame queue (frames); older frames are dropped when it is full.
DEFAULT_QUEUE_FRAMES = 8


@dataclass(frozen=True)
class SourceFrame:
    """The bodies of one sensor frame: ``bodies`` (each a :class:`Skeleton` with its ``body_id``; possibly
    none), ``t_arrival`` s on the source's clock, ``index`` the frame's number in this source (0, 1, ...);
    ``t_capture`` s when the camera captured the frame, for sources that know it (None otherwise)."""

    bodies: tuple[Skeleton, ...]
    t_arrival: float
    index: int
    t_capture: float | None = None


@runtime_checkable
class LiveSource(Protocol):
    """What the runtime needs of a source. ``start`` is idempotent; ``get``/``latest`` never block."""

    def start(self) -> None: ...

    def get(self) -> SourceFrame | None: ...

    def latest(self) -> SourceFrame | None: ...

    def close(self) -> None: ...

    @property
    def done(self) -> bool:
        """True when the source will produce no more frames (a replay that ended, a thread that died)."""
        ...

    def stats(self) -> dict[str, Any]: ...


class _FrameQueue:
    """A bounded latest-wins queue of frames plus the newest frame, shared by every source."""

    def __init__(self, maxsize: int) -> None:
        if maxsize < 1:
            raise ValueError(f"queue size must be >= 1 frame, got {maxsize}")
        self._q: queue.Queue[SourceFrame] = queue.Queue(maxsize=maxsize)
        self._latest: SourceFrame | None = None
        self._lock = threading.Lock()
        self.frames = 0
        self.dropped = 0

    def put(self, frame: SourceFrame) -> None:
        with self._lock:
            self._latest = frame
            self.frames += 1
        while True:
            try:
                self._q.put_nowait(frame)
                return
            except queue.Full:
                try:
                    self._q.get_nowait()
                    with self._lock:
                        self.dropped += 1
                except queue.Empty:
                    pass

    def get(self) -> SourceFrame | None:
        try:
            return self._q.get_nowait()
        except queue.Empty:
            return None

    def latest(self) -> SourceFrame | None:
        with self._lock:
            return self._latest


class ThreadedSource:
    """Base of the thread-backed sources: subclasses implement :meth:`_produce`, which loops until
    :attr:`stopping` is set, calling :meth:`_publish` for each frame. The thread ends when ``_produce``
    returns (then :attr:`done` is True) or raises (the exception is kept in :attr:`error`, and counted)."""

    name = "source"

    def __init__(self, clock: Clock | None = None, queue_frames: int = DEFAULT_QUEUE_FRAMES) -> None:
        self.clock: Clock = clock if clock is not None else MonotonicClock()
        self._frames = _FrameQueue(queue_frames)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._done = threading.Event()
        self._index = 0
        self.error: BaseException | None = None
        #: Rejected or failed inputs by reason (bad datagrams, unreadable camera frames, ...).
        self.errors: Counter[str] = Counter()

    # ------------------------------------------------------------------------------------------- the protocol

    def start(self) -> None:
        if self._thread is None:
            self._thread = threading.Thread(target=self._main, name=f"kinemimic-{self.name}", daemon=True)
            self._thread.start()

    def get(self) -> SourceFrame | None:
        return self._frames.get()

    def latest(self) -> SourceFrame | None:
        return self._frames.latest()

    def close(self, timeout_s: float = 2.0) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout_s)
        self._release()

    @property
    def done(self) -> bool:
        return self._done.is_set()

    @property
    def stopping(self) -> bool:
        return self._stop.is_set()

    def stats(self) -> dict[str, Any]:
        return {
            "kind": self.name,
            "frames": self._frames.frames,
            "dropped": self._frames.dropped,
            "errors": dict(self.errors),
            "failed": None if self.error is None else repr(self.error),
        }

    def __enter__(self) -> ThreadedSource:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ----------------------------------------------------------------------------------------- for subclasses

    def _produce(self) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _release(self) -> None:
        """Free resources (sockets, models) after the thread ended; called by :meth:`close`."""

    def _publish(
        self, bodies: Iterable[Skeleton], t_arrival: float | None = None, t_capture: float | None = None
    ) -> SourceFrame:
        t = self.clock.now() if t_arrival is None else float(t_arrival)
        frame = SourceFrame(tuple(bodies), t, self._index, None if t_capture is None else float(t_capture))
        self._index += 1
        self._frames.put(frame)
        return frame

    def _wait_until(self, t: float) -> bool:
        """Sleep until clock time ``t`` s or until closed; False when closed."""
        while not self._stop.is_set():
            remaining = t - self.clock.now()
            if remaining <= 0:
                return True
            self._stop.wait(min(remaining, 0.05))
        return False

    def _main(self) -> None:
        try:
            self._produce()
        except Exception as exc:  # the thread must not die silently: the runtime sees done + error
            self.error = exc
            self.errors[type(exc).__name__] += 1
        finally:
            self._done.set()


# ------------------------------------------------------------------------------------------------------------
# Scenes: recordings played as bodies in one camera view.
