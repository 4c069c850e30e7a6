"""Loop statistics: tick timing, missed ticks, and skeleton-arrival-to-bytes-written latency.

Every sample is kept in s in a bounded window (the most recent ``window`` values, 200 000 by default: more
than an hour at 50 Hz); summaries are reported in ms (``p50``, ``p99``, ``max``) as plain dicts ready for
JSON.
"""

from __future__ import annotations

from collections import deque
from typing import Any

from kinemimic.timing import summary_ms

__all__ = ["LoopStats"]

DEFAULT_WINDOW = 200_000


class LoopStats:
    """Per-tick timing of the loop: period (s since the previous tick's start), jitter, compute time, misses.

    ``jitter`` is the actual tick start minus its deadline (>= 0 with an honest clock); ``compute`` is the
    time from the tick's start to the end of its work (commands handed to the sinks). A missed tick is a
    deadline that passed by more than one period before the loop could start it: it is skipped, not caught up.
    """

    def __init__(self, window: int = DEFAULT_WINDOW) -> None:
        self.ticks = 0
        self.missed = 0
        self.period: deque[float] = deque(maxlen=window)
        self.jitter: deque[float] = deque(maxlen=window)
        self.compute: deque[float] = deque(maxlen=window)
        self._last_start: float | None = None

    def tick(self, start: float, jitter: float, compute: float) -> None:
        """Record one executed tick that started at ``start`` s, ``jitter`` s late, working ``compute`` s."""
        self.ticks += 1
        if self._last_start is not None:
            self.period.append(start - self._last_start)
        self._last_start = start
        self.jitter.append(jitter)
        self.compute.append(compute)

    def miss(self, n: int = 1) -> None:
        """Record ``n`` skipped deadlines."""
        self.missed += int(n)

    def as_dict(self) -> dict[str, Any]:
        return {
            "ticks": self.ticks,
            "missed_ticks": self.missed,
            "period_ms": summary_ms(self.period),
            "jitter_ms": summary_ms(self.jitter),
            "compute_ms": summary_ms(self.compute),
        }
