"""Finding the calibration offsets (paper §6.1): constant joint offsets that make the robot, in its initial
pose, stand upright on its own.

On the real robot the paper's authors adjusted the foot joints by hand until it stood upright. Here the same
procedure runs on the simulated robot, whose servos each settle off their target by a backlash drawn per run:
stand it in the initial pose, read the torso's inclination from its IMU, probe how the inclination answers
one degree of ankle pitch and of ankle roll, then turn both ankles against the inclination, let it settle, and
repeat until the torso is level.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from kinemimic.robot.model import RobotModel
from kinemimic.sim.physics import Simulation

FloatArray = NDArray[np.float64]

ANKLES = ("l_ankle_pitch", "l_ankle_roll", "r_ankle_pitch", "r_ankle_roll")


@dataclass(frozen=True)
class CalibrationResult:
    """Offsets (rad) per ankle joint name, the torso tilt before and after (rad), and the rounds it took."""

    offsets_rad: dict[str, float]
    tilt_before_rad: float
    tilt_after_rad: float
    rounds: int


def _settle(sim: Simulation, q: FloatArray, seconds: float) -> None:
    for _ in range(int(round(seconds / 0.02))):
        sim.command(q)
        sim.advance()


def find_foot_offsets(
    robot: RobotModel, seed: int = 0, rounds: int = 12, settle_s: float = 0.6, tolerance_deg: float = 0.2
) -> CalibrationResult:
    """Ankle offsets that level the simulated robot's torso in its standing pose (servo backlash from ``seed``)."""
    idx = {name: robot.role(name) for name in ANKLES}
    if any(i is None for i in idx.values()):
        missing = [n for n, i in idx.items() if i is None]
        raise ValueError(f"{robot.name} has no joint with role(s) {missing}")
    sim = Simulation(robot, seed=seed)
    off = np.zeros(robot.n)
    q0 = robot.standing_q
    _settle(sim, q0, 1.0)
    roll, pitch = sim.imu_inclination()
    before = float(np.hypot(roll, pitch))
    pitch_j = [idx["l_ankle_pitch"], idx["r_ankle_pitch"]]
    roll_j = [idx["l_ankle_roll"], idx["r_ankle_roll"]]

    def tilt_with(o: FloatArray) -> FloatArray:
        _settle(sim, q0 + o, settle_s)
        return np.array(sim.imu_inclination())

    # how the torso's (roll, pitch) answers the ankles' pitch and roll offsets, probed by one degree each
    probe = np.deg2rad(1.0)
    base = tilt_with(off)
    J = np.zeros((2, 2))
    for col, joints in enumerate((pitch_j, roll_j)):
        o = off.copy()
        o[joints] += probe
        J[:, col] = (tilt_with(o) - base) / probe
    _settle(sim, q0 + off, settle_s)
    done = 0
    for _ in range(rounds):
        tilt = np.array(sim.imu_inclination())
        if np.degrees(np.hypot(*tilt)) < tolerance_deg:
            break
        done += 1
        step = np.linalg.lstsq(J, -tilt, rcond=None)[0]
        off[pitch_j] += 0.8 * step[0]
        off[roll_j] += 0.8 * step[1]
        _settle(sim, q0 + off, settle_s)
    roll, pitch = sim.imu_inclination()
    offsets = {robot.joint_names[int(i)]: float(off[int(i)]) for i in idx.values()}  # type: ignore[arg-type]
    return CalibrationResult(offsets, before, float(np.hypot(roll, pitch)), done)
