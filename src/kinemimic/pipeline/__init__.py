"""The stages chained for one robot: operator's skeleton → retarget → filters → balance → calibration.

:class:`Pipeline` is the driver (:mod:`.driver`); :mod:`.kernel` fuses the stages into one compiled loop over
frames; :class:`ImuFeedback` feeds a sink's measured IMU back into it (:mod:`.imu_feedback`).
"""

from kinemimic.pipeline.driver import (
    Pipeline,
    PipelineResult,
    PipelineSettings,
    describe_settings,
    settings_from_options,
)
from kinemimic.pipeline.imu_feedback import ImuFeedback

__all__ = [
    "ImuFeedback",
    "Pipeline",
    "PipelineResult",
    "PipelineSettings",
    "describe_settings",
    "settings_from_options",
]
