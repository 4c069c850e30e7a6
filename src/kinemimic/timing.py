"""Clocks for the real-time loop: one protocol, a precise monotonic clock, and a fake one for tests.

Times are seconds (float) on one clock's own time base; only differences between readings of the same clock
mean anything. Every part of the runtime that stamps a time (sources, sinks, the loop) takes the clock it
uses, so a test can drive the whole loop on a :class:`FakeClock` without a single real sleep.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable
from typing import Any, Protocol, runtime_checkable

import numpy as np

__all__ = ["Clock", "FakeClock", "MonotonicClock", "WriteLog", "run_on_deadlines", "summary_ms"]

#: samples a :class:`WriteLog` keeps (more than an hour at 50 Hz)
DEFAULT_WINDOW = 200_000


@runtime_checkable
class Clock(Protocol):
    """A source of time (s) that can wait until a given instant."""

    def now(self) -> float:
        """The current time in s."""
        ...

    def sleep_until(self, t: float) -> None:
        """Return at (or as soon as possible after) time ``t`` s; return at once when ``t`` is past."""
        ...


class MonotonicClock:
    """``time.perf_counter`` with low-jitter waits: a coarse ``time.sleep`` then a short spin.

    The OS sleep overshoots by tens to hundreds of microseconds (timer slack, scheduling); the clock sleeps
    until ``spin_s`` (default 1 ms) before the target and spins on ``perf_counter`` for the rest. The spin
    costs about ``spin_s * rate`` of one core (5 % at 50 Hz). All instances share one time base, so a source
    thread and the loop can stamp times on separate instances and compare them.
    """

    def __init__(self, spin_s: float = 0.001) -> None:
        if not spin_s >= 0.0:
            raise ValueError(f"MonotonicClock: spin_s must be >= 0 s, got {spin_s}")
        self.spin_s = float(spin_s)

    def now(self) -> float:
        return time.perf_counter()

    def sleep_until(self, t: float) -> None:
        remaining = t - time.perf_counter()
        if remaining > self.spin_s:
            time.sleep(remaining - self.spin_s)
        while time.perf_counter() < t:
            pass


class FakeClock:
    """A clock for tests: ``sleep_until`` advances the time instantly, ``advance`` simulates work.

    Thread-safe, but deterministic only when one thread drives it (the loop under test); fakes of sources and
    pipelines read it (``now``) or spend time on it (``advance``) to script a timeline.
    """

    def __init__(self, t0: float = 0.0) -> None:
        self._t = float(t0)
        self._lock = threading.Lock()
        #: How many times ``sleep_until`` was called with a time in the future (each would be a real sleep).
        self.sleeps = 0

    def now(self) -> float:
        with self._lock:
            return self._t

    def sleep_until(self, t: float) -> None:
        with self._lock:
            if t > self._t:
                self._t = float(t)
                self.sleeps += 1

    def advance(self, dt: float) -> None:
        """Move the time forward by ``dt`` s (>= 0), as work that takes that long would."""
        if dt < 0:
            raise ValueError(f"FakeClock.advance: dt must be >= 0 s, got {dt}")
        with self._lock:
            self._t += float(dt)


def run_on_deadlines(
    clock: Clock,
    period_s: float,
    t0: float,
    finished: Callable[[], bool],
    tick: Callable[[float], None],
    stats: Any,
) -> None:
    """Call ``tick(now)`` at the absolute deadlines ``t0 + k * period_s`` until ``finished()``: no drift from
    repeated sleeps. A tick that starts more than one period late is counted missed (``stats.miss(n)``) and
    skipped to the next deadline, never caught up; each tick reports ``stats.tick(now, late, compute)``."""
    k = 0
    while not finished():
        deadline = t0 + k * period_s
        clock.sleep_until(deadline)
        now = clock.now()
        late = now - deadline
        if late > period_s:
            k_next = math.floor((now - t0) / period_s) + 1
            stats.miss(k_next - k)
            k = k_next
            continue
        tick(now)
        stats.tick(now, late, clock.now() - now)
        k += 1


def summary_ms(values_s: Iterable[float]) -> dict[str, Any]:
    """``{"n", "p50", "p99", "max"}`` of ``values_s`` (s), the three statistics in ms; None when empty."""
    a = np.fromiter(values_s, dtype=np.float64)
    if a.size == 0:
        return {"n": 0, "p50": None, "p99": None, "max": None}
    p50, p99 = np.percentile(a, [50.0, 99.0]) * 1e3
    return {
        "n": int(a.size),
        "p50": round(float(p50), 4),
        "p99": round(float(p99), 4),
        "max": round(float(a.max() * 1e3), 4),
    }


class WriteLog:
    """What a sink wrote and when: ``(t_written, t_arrival)`` pairs, thread-safe (the sink's thread records).

    ``t_written`` is the clock time at which the bytes left (the write call returned); ``t_arrival`` the
    arrival time of the skeleton that produced the command, None for commands no fresh skeleton drove (holds,
    ramps). Both on the runtime's clock.
    """

    def __init__(self, window: int = DEFAULT_WINDOW) -> None:
        self._lock = threading.Lock()
        self._latency: deque[float] = deque(maxlen=window)
        self.writes = 0

    def record(self, t_written: float, t_arrival: float | None) -> None:
        with self._lock:
            self.writes += 1
            if t_arrival is not None:
                self._latency.append(t_written - t_arrival)

    def latencies(self) -> list[float]:
        """The latencies (s) recorded so far, oldest first."""
        with self._lock:
            return list(self._latency)
