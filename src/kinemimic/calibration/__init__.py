"""Calibration (paper §6.1): per-robot constant joint offsets, their file (:mod:`.offsets`) and how they are
found on the simulated robot (:mod:`.find`)."""

from kinemimic.calibration.offsets import Calibration

__all__ = ["Calibration"]
