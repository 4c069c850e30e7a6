"""What a sink is: :class:`Sink`, the interface the live loop hands each command to, and the few sinks every
run can use — :class:`NullSink`, :class:`ListSink` and :class:`ThreadedSink`, which runs a blocking
:class:`Writer` in its own thread. ``send`` never blocks the loop; ``close`` ends the sink after the run's final
ramp into the safe pose.
"""

from __future__ import annotations

import logging
import queue
import threading
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from kinemimic.errors import KinemimicError
from kinemimic.motion import JointCommand
from kinemimic.timing import Clock, MonotonicClock, WriteLog

__all__ = ["ListSink", "NullSink", "Sink", "ThreadedSink", "Writer", "send_all"]

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]



@runtime_checkable
class Sink(Protocol):
    """Where commands go. ``send`` must not block (a sink that does I/O hands the command to its own thread);
    ``t_arrival`` is the arrival time (s, runtime clock) of the skeleton that produced ``cmd`` (its capture
    time when the source gives one: a camera), None for a command no fresh skeleton drove. A sink may expose
    ``write_log`` (:class:`WriteLog`) to report when bytes were written."""

    def send(self, cmd: JointCommand, t_arrival: float | None) -> None: ...

    def close(self) -> None: ...


class Writer(Protocol):
    """A blocking writer (a serial link, a file) for :class:`ThreadedSink`: ``write`` returns once the bytes
    are out."""

    def write(self, cmd: JointCommand) -> None: ...

    def close(self) -> None: ...


class NullSink:
    """Discards every command, recording the time it was "written" (now)."""

    def __init__(self, clock: Clock | None = None) -> None:
        self.clock = clock if clock is not None else MonotonicClock()
        self.write_log = WriteLog()

    def send(self, cmd: JointCommand, t_arrival: float | None) -> None:
        self.write_log.record(self.clock.now(), t_arrival)

    def close(self) -> None:
        pass


class ListSink:
    """Keeps every command (for tests): ``commands``, ``arrivals`` (t_arrival or None) and ``written``
    times."""

    def __init__(self, clock: Clock | None = None) -> None:
        self.clock = clock if clock is not None else MonotonicClock()
        self.write_log = WriteLog()
        self.commands: list[JointCommand] = []
        self.arrivals: list[float | None] = []
        self.written: list[float] = []
        self.closed = False
        self._lock = threading.Lock()

    def send(self, cmd: JointCommand, t_arrival: float | None) -> None:
        t = self.clock.now()
        with self._lock:
            self.commands.append(cmd)
            self.arrivals.append(t_arrival)
            self.written.append(t)
        self.write_log.record(t, t_arrival)

    def write(self, cmd: JointCommand) -> None:
        """As a :class:`Writer` (behind a :class:`ThreadedSink`): keep ``cmd``."""
        with self._lock:
            self.commands.append(cmd)
            self.written.append(self.clock.now())

    def close(self) -> None:
        self.closed = True

    @property
    def q(self) -> FloatArray:
        """All commanded poses, (T, n) rad."""
        with self._lock:
            return np.array([c.q for c in self.commands])

    @property
    def t(self) -> FloatArray:
        """Their times, (T,) s."""
        with self._lock:
            return np.array([c.t for c in self.commands])


_CLOSE = object()


class ThreadedSink:
    """Runs a blocking :class:`Writer` in its own thread behind a bounded latest-wins queue.

    ``send`` never blocks: when the writer falls behind, the oldest queued commands are dropped (``dropped``),
    since only the newest pose matters to a position servo. :meth:`close` waits for the queue to drain (so the
    final commands of a run, the ramp into the safe pose, are written), then closes the writer. The write time
    of each command is recorded in ``write_log``; a writer error (:class:`KinemimicError`) is counted in
    ``errors`` and the thread goes on (a link may come back).
    """

    def __init__(self, writer: Writer, clock: Clock | None = None, maxsize: int = 2, name: str = "sink") -> None:
        self.writer = writer
        self.clock = clock if clock is not None else MonotonicClock()
        self.write_log = WriteLog()
        self.dropped = 0
        self.errors = 0
        self.last_error: BaseException | None = None
        self._q: queue.Queue[Any] = queue.Queue(maxsize=maxsize)
        self._closed = False
        self._thread = threading.Thread(target=self._main, name=f"kinemimic-{name}", daemon=True)
        self._thread.start()

    def send(self, cmd: JointCommand, t_arrival: float | None) -> None:
        if self._closed:
            return
        item = (cmd, t_arrival)
        while True:
            try:
                self._q.put_nowait(item)
                return
            except queue.Full:
                try:
                    self._q.get_nowait()
                    self.dropped += 1
                except queue.Empty:
                    pass

    def _main(self) -> None:
        while True:
            item = self._q.get()
            if item is _CLOSE:
                return
            cmd, t_arrival = item
            try:
                self.writer.write(cmd)
            except KinemimicError as exc:
                self.errors += 1
                self.last_error = exc
                continue
            self.write_log.record(self.clock.now(), t_arrival)

    def close(self, timeout_s: float = 2.0) -> None:
        if self._closed:
            return
        self._closed = True
        self._q.put(_CLOSE)
        self._thread.join(timeout_s)
        if self._thread.is_alive():
            log.warning("sink writer did not finish within %.1f s", timeout_s)
        self.writer.close()


def send_all(sinks: Any, cmd: JointCommand, t_arrival: float | None) -> list[tuple[Any, KinemimicError]]:
    """``cmd`` to every sink; a sink that fails (:class:`KinemimicError`: a link may come back) does not keep
    it from the others. Returns the failures, (sink, error), for the caller to count and report."""
    failed: list[tuple[Any, KinemimicError]] = []
    for sink in sinks:
        try:
            sink.send(cmd, t_arrival)
        except KinemimicError as exc:
            failed.append((sink, exc))
    return failed
