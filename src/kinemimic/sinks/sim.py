"""The robot in MuJoCo physics as a sink: :class:`SimSink` steps the simulated robot live on the commands it
gets and reports whether it fell; its simulated IMU and gyroscope can be fed back to the balance stage
(:class:`kinemimic.pipeline.ImuFeedback`)."""

from __future__ import annotations

import math
import threading
from typing import Any

import numpy as np
from numpy.typing import NDArray

from kinemimic.errors import ConfigError
from kinemimic.motion import JointCommand
from kinemimic.robot.model import RobotModel
from kinemimic.sim.virtual_robot import LivePhysics
from kinemimic.timing import MonotonicClock

__all__ = ["SimSink"]

FloatArray = NDArray[np.float64]


class SimSink:
    """The robot in MuJoCo physics, driven live by the commands.

    With ``threaded`` (the default) the simulation steps in its own thread at ``rate_hz`` on the real clock
    (absolute deadlines), each step commanding the newest pose received (servos hold their last target), so
    the loop only stores the pose. ``threaded=False`` steps once per command inside ``send`` (deterministic,
    for tests on a fake clock). ``seed`` draws the servos' backlash offsets; ``backlash=False`` removes them.
    :meth:`measured_up` and :meth:`imu_rp` are the simulated IMU's readings, for :class:`ImuFeedback`
    (``imu`` records that the spec asked for it). :meth:`report` says whether the robot fell, when, and its
    largest tilt.

    The simulation has its own copy of the robot model: the pipeline's model is not thread-safe.
    """

    def __init__(
        self,
        robot: RobotModel,
        *,
        rate_hz: float = 50.0,
        seed: int = 0,
        backlash: bool = True,
        imu: bool = False,
        threaded: bool = True,
    ) -> None:
        if not (rate_hz > 0 and math.isfinite(rate_hz)):
            raise ConfigError(f"sim sink: rate_hz={rate_hz} must be a positive number of Hz")
        self.robot = robot
        self.rate_hz = float(rate_hz)
        self.imu = bool(imu)
        self.threaded = bool(threaded)
        own_model = RobotModel(robot.profile_path, robot.profile)
        self.physics = LivePhysics(own_model, seed=seed, backlash=backlash, dt_s=1.0 / self.rate_hz)
        self.commands = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        if self.threaded:
            self._thread = threading.Thread(target=self._main, name="kinemimic-sim", daemon=True)
            self._thread.start()

    def send(self, cmd: JointCommand, t_arrival: float | None) -> None:
        self.commands += 1
        self.physics.set_target(cmd.q)
        if not self.threaded:
            self.physics.step()

    def _main(self) -> None:
        clock = MonotonicClock(spin_s=0.0)
        period = 1.0 / self.rate_hz
        t0 = clock.now()
        k = 0
        while not self._stop.is_set():
            deadline = t0 + k * period
            remaining = deadline - clock.now()
            if remaining > 0 and self._stop.wait(remaining):
                return
            self.physics.step()
            k = max(k + 1, math.floor((clock.now() - t0) / period))  # late: skip, do not catch up

    def imu_rp(self) -> tuple[float, float]:
        """The simulated IMU's torso inclination (roll, pitch) rad, as of the latest step."""
        return self.physics.imu_rp()

    def measured_up(self) -> FloatArray | None:
        """The world's up (3,) in the torso frame as the simulated IMU measures it (None before a step)."""
        return self.physics.up_torso()

    def measured_gyro(self) -> FloatArray | None:
        """The torso's angular velocity (3,) rad/s as the simulated gyroscope measures it (None before a step)."""
        return self.physics.gyro()

    @property
    def fell(self) -> bool:
        return self.physics.fell

    def close(self, timeout_s: float = 2.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)

    def report(self) -> dict[str, Any]:
        return {"sink": "sim", "commands": self.commands, "imu_feedback": self.imu, **self.physics.summary()}

    def __repr__(self) -> str:
        return f"SimSink({self.robot.name!r})"
