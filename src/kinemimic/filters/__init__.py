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

__all__ = [
    "FilterSettings",
    "MovingAverage",
    "OutlierGate",
    "VelocityLimit",
    "average_frame",
    "clamp",
    "gate_frame",
    "velocity_frame",
    "window_samples",
]
