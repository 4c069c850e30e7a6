"""The IMU fed back to the pipeline (paper §5.4): :class:`ImuFeedback` wraps a pipeline and passes the ground's
inclination under the support foot, estimated from a sink's measured up direction, to each step."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kinemimic.balance.imu import GroundTilt, ImuSettings
from kinemimic.motion import JointCommand

__all__ = ["ImuFeedback"]

FloatArray = NDArray[np.float64]


class ImuFeedback:
    """A pipeline whose ``step`` gets the IMU correction of paper §5.4, the ground's inclination under the
    support foot (:class:`kinemimic.balance.imu.GroundTilt`), from the robot's measured up direction
    ``measured_up()`` (3,) in the torso frame (e.g. :meth:`SimSink.measured_up`; None: no reading yet), its
    gyroscope ``measured_gyro()`` (3,) rad/s (optional) and the joint angles last commanded.

    Everything else (``hold``, ``mode``, ``robot``, ``calibration``) is the wrapped pipeline's, so the runtime
    takes it in the pipeline's place; ``reset`` also clears the estimate.
    """

    def __init__(
        self,
        pipeline: Any,
        measured_up: Callable[[], ArrayLike | None],
        measured_gyro: Callable[[], ArrayLike | None] | None = None,
        settings: ImuSettings | None = None,
    ) -> None:
        object.__setattr__(self, "pipeline", pipeline)
        object.__setattr__(self, "measured_up", measured_up)
        object.__setattr__(self, "measured_gyro", measured_gyro)
        object.__setattr__(self, "ground", GroundTilt(pipeline.robot, settings))
        object.__setattr__(self, "_q_last", None)

    @property
    def correction_rp(self) -> FloatArray:
        """The inclination (roll, pitch) rad passed to the balance."""
        return self.ground.rp.copy()

    def step(self, skeleton: Any) -> JointCommand:
        up = self.measured_up()
        q = self._q_last
        rp = self.ground.rp
        if up is not None and q is not None:
            gyro = self.measured_gyro() if self.measured_gyro is not None else None
            rp = self.ground.update(up, q, gyro)
        cmd = self.pipeline.step(skeleton, imu_rp=(float(rp[0]), float(rp[1])))
        object.__setattr__(self, "_q_last", cmd.q)
        return cmd

    def hold(self, t: float) -> JointCommand:
        cmd = self.pipeline.hold(t)
        object.__setattr__(self, "_q_last", cmd.q)
        return cmd

    def reset(self) -> None:
        self.ground.reset()
        object.__setattr__(self, "_q_last", None)
        self.pipeline.reset()

    def __getattr__(self, name: str) -> Any:
        return getattr(self.pipeline, name)

    def __setattr__(self, name: str, value: Any) -> None:
        setattr(self.pipeline, name, value)  # ``mode`` switches reach the pipeline
