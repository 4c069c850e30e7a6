"""Camera-to-wire latency: from the instant a camera frame was captured to the command it drove on the wire.

A camera or video source stamps each frame with its capture time (``SourceFrame.t_capture``; its ``stats()``
say ``"capture_time": True`` and give ``pose_ms``, the pose model's time per frame), and the runtime hands the
sinks that time as the command's origin, so their write logs measure capture to bytes written: the pose
stage, the wait for a tick, the pipeline and the write. The moving-average filter adds a delay of its own
that no timestamp shows: a mean of the last ``W`` samples lags the signal by ``(W - 1) / 2`` samples (its
group delay), at the rate the pipeline is stepped (one step per fresh skeleton). :func:`camera_latency` adds
that delay, for the arms (the shortest window) and the legs (``kinemimic.filters.FilterSettings``), to the
measured latencies.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from kinemimic.filters import window_samples
from kinemimic.timing import summary_ms

__all__ = ["camera_latency", "filter_delay_s"]


def filter_delay_s(pipeline: Any, step_rate_hz: float) -> dict[str, float] | None:
    """The moving average's group delay (s) ``{"arms", "legs", "trunk"}`` of ``pipeline`` (its
    ``settings.filters`` and ``stream_rate_hz``) stepped at ``step_rate_hz``; None when unknown."""
    settings = getattr(getattr(pipeline, "settings", None), "filters", None)
    rate = getattr(pipeline, "stream_rate_hz", None)
    if settings is None or rate is None or not step_rate_hz > 0:
        return None
    one = np.ones(1, bool)
    windows = {
        "arms": window_samples(settings, rate)[0],
        "legs": window_samples(settings, rate, legs=one)[0],
        "trunk": window_samples(settings, rate, trunk=one)[0],
    }
    return {k: float((w - 1) / 2.0 / step_rate_hz) for k, w in windows.items()}


def camera_latency(
    source_stats: dict[str, Any] | None,
    latencies_s: Sequence[float],
    pipeline: Any,
    step_intervals_s: Sequence[float],
) -> dict[str, Any]:
    """``{"pose_ms", "camera_to_wire_ms"}`` for a source that stamps capture times, else ``{}``.

    ``latencies_s``: capture to bytes written (s), from the sinks' write logs; ``step_intervals_s``: the
    intervals (s) between pipeline steps. ``camera_to_wire_ms`` holds ``capture_to_wire`` (measured),
    ``filter_delay`` (ms per joint group, at the median step rate), and ``p50`` / ``p99`` of the measured
    latency plus the arms' filter delay, with ``legs_p50`` / ``legs_p99`` the same with the legs' delay.
    """
    if not source_stats or not source_stats.get("capture_time"):
        return {}
    measured = summary_ms(latencies_s)
    out: dict[str, Any] = {"pose_ms": source_stats.get("pose_ms")}
    steps = np.asarray(step_intervals_s, dtype=np.float64)
    rate = 1.0 / float(np.median(steps)) if steps.size and np.median(steps) > 0 else 0.0
    delay = filter_delay_s(pipeline, rate)
    entry: dict[str, Any] = {
        "capture_to_wire": measured,
        "step_rate_hz": round(rate, 2) if rate else None,
        "filter_delay": None if delay is None else {k: round(v * 1e3, 2) for k, v in delay.items()},
    }
    for key, group in (("", "arms"), ("legs_", "legs")):
        for q in ("p50", "p99"):
            v = measured[q]
            entry[key + q] = None if v is None or delay is None else round(v + delay[group] * 1e3, 2)
    out["camera_to_wire_ms"] = entry
    return out
