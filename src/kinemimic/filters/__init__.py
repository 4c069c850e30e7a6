"""Configuration correction (paper §4.4): outlier gate, moving average, joint limits, velocity limit."""

from kinemimic.filters.correction import (
    FilterSettings,
    MovingAverage,
    OutlierGate,
    VelocityLimit,
    average_frame,
    clamp,
    gate_frame,
    velocity_frame,
    window_samples,
)
from kinemimic.filters.smoothing import (
    FILTER_CHOICES,
    LIVE_PRESETS,
    PRESETS,
    OneEuro,
    euro_frame,
    for_source,
    per_joint,
    smooth,
    zero_phase,
)

__all__ = [
    "FILTER_CHOICES",
    "LIVE_PRESETS",
    "PRESETS",
    "FilterSettings",
    "OneEuro",
    "euro_frame",
    "for_source",
    "smooth",
    "zero_phase",
    "MovingAverage",
    "OutlierGate",
    "VelocityLimit",
    "average_frame",
    "clamp",
    "gate_frame",
    "per_joint",
    "velocity_frame",
    "window_samples",
]
