"""The IMU correction (paper §5.4): the ground's inclination under the support foot, from the robot's IMU.

The balance makes each sole normal to V, the direction from the support to the COM. On tilted ground V has to
be the world's up instead, so the soles are turned against V by the ground's inclination: the balance's
``imu_rp`` (roll, pitch), which "adds the inclination angles obtained from the IMU to the orientation of V".

The estimate compares two directions in the torso frame: the support sole's normal, by forward kinematics of
the joint angles last commanded, and the world's up as the IMU measures it. While the sole lies flat on the
ground, the rotation taking the second onto the first is the ground's inclination, whatever the robot's lean
and whatever correction is already applied (turning the ankles turns the torso with them). It is a measurement
of the ground, low-pass filtered over ``time_constant_s``, not a loop closed on the robot's lean. On flat ground
it only sees the servos' backlash, a degree or two.

The comparison is wrong while the robot rocks on a sole's edge or the servos lag a fast command, so the
estimate is held while the gyroscope's rate or the commanded sole's turn exceeds ``max_rate_deg_s``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from kinemimic.errors import ConfigError
from kinemimic.robot.model import RobotModel

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class ImuSettings:
    """``time_constant_s``: the low-pass filter of the ground's inclination; ``limit_deg``: the largest
    inclination corrected; ``max_rate_deg_s``: above this gyroscope rate (or turn of the commanded support
    sole) the estimate is held; ``double_support_m``: soles this close to one plane are both support;
    ``com_inside_m``: the estimate is held unless the COM, projected along the measured up onto the support
    soles' plane, lies this far inside them (a sole lies flat only with the weight over it)."""

    enabled: bool = True
    time_constant_s: float = 1.0
    limit_deg: float = 15.0
    max_rate_deg_s: float = 20.0
    double_support_m: float = 0.005
    com_inside_m: float = 0.01

    def __post_init__(self) -> None:
        for name in ("time_constant_s", "limit_deg", "max_rate_deg_s", "double_support_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"IMU settings: {name}={v} must be a positive number")
        if not (math.isfinite(self.com_inside_m) and self.com_inside_m >= 0):
            raise ConfigError(f"IMU settings: com_inside_m={self.com_inside_m} must be a number >= 0")


def rotation_rp(a: FloatArray, b: FloatArray) -> tuple[float, float]:
    """The (roll, pitch) rad — about x and y — of the smallest rotation taking unit vector ``a`` onto ``b``."""
    ax, ay, az = float(a[0]), float(a[1]), float(a[2])
    bx, by, bz = float(b[0]), float(b[1]), float(b[2])
    cx, cy, cz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
    s = math.sqrt(cx * cx + cy * cy + cz * cz)
    if s < 1e-12:
        return 0.0, 0.0
    angle = math.atan2(s, ax * bx + ay * by + az * bz)
    return cx / s * angle, cy / s * angle


def inside_convex(points: FloatArray, p: FloatArray) -> float:
    """How far (m) 2-D point ``p`` lies inside the convex hull of ``points`` (k, 2): the least distance to the
    lines of its edges (negative outside, there only a bound). No loops: an edge is a pair of points with
    every point on its left."""
    d = points[None, :, :] - points[:, None, :]  # d[i, j] = p_j - p_i
    rel = points[None, None, :, :] - points[:, None, None, :]  # p_k - p_i
    side = d[:, :, None, 0] * rel[..., 1] - d[:, :, None, 1] * rel[..., 0]
    length = np.hypot(d[..., 0], d[..., 1])
    edge = (length > 1e-9) & (side >= -1e-12 * np.maximum(length, 1.0)[..., None]).all(axis=2)
    if not edge.any():
        return -math.inf
    q = p[None, :] - points  # p - p_i
    dist = (d[..., 0] * q[:, None, 1] - d[..., 1] * q[:, None, 0]) / np.where(edge, length, 1.0)
    return float(dist[edge].min())


class GroundTilt:
    """The ground's inclination (roll, pitch) rad in the torso frame, estimated tick by tick (see the module
    docstring). ``update`` takes the IMU's world up in the torso frame, the joint angles commanded for the pose
    the robot now holds, and the gyroscope's rate (rad/s, torso frame; None: no gyroscope); it returns the
    filtered estimate, the balance's ``imu_rp``. ``dt_s``: the period of the updates."""

    def __init__(self, robot: RobotModel, settings: ImuSettings | None = None, dt_s: float = 0.02) -> None:
        if not (math.isfinite(dt_s) and dt_s > 0):
            raise ConfigError(f"IMU: dt_s={dt_s} must be a positive number of seconds")
        self.robot = robot
        self.settings = settings or ImuSettings()
        self.dt_s = float(dt_s)
        self._data = mujoco.MjData(robot.model)  # its own: the pipeline's model data is the pipeline's
        m = robot.model
        self._sites = np.array([robot.sites["l_sole"], robot.sites["r_sole"]])
        self._bodies = np.array([int(m.site_bodyid[s]) for s in self._sites])
        self._mass = np.asarray(m.body_mass, dtype=np.float64)
        self._mass_sum = float(self._mass.sum())
        self._corner_x = robot.sole_half_length_m * np.array([-1.0, 1.0, 1.0, -1.0])
        self._corner_y = robot.sole_half_width_m * np.array([-1.0, -1.0, 1.0, 1.0])
        self._alpha = min(self.dt_s / self.settings.time_constant_s, 1.0)
        self._limit = math.radians(self.settings.limit_deg)
        self._max_turn = math.radians(self.settings.max_rate_deg_s) * self.dt_s
        self.reset()

    def reset(self) -> None:
        self.rp = np.zeros(2)
        self.held = 0
        self._normal_prev: FloatArray | None = None

    def sole_normals(self, q: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """The soles' normals (2, 3) and centres (2, 3) in the torso frame at joint angles ``q`` (n,)."""
        normals, centres = self._soles(self._fk(q))
        return normals.copy(), centres.copy()

    def _soles(self, d: mujoco.MjData) -> tuple[FloatArray, FloatArray]:
        return d.xmat[self._bodies].reshape(2, 3, 3)[:, :, 2], d.site_xpos[self._sites]

    def _fk(self, q: ArrayLike) -> mujoco.MjData:
        d = self._data
        d.qpos[:] = self.robot.qpos(np.asarray(q, dtype=np.float64))
        mujoco.mj_kinematics(self.robot.model, d)
        return d

    def _com_inside(self, d: mujoco.MjData, up: FloatArray, n: FloatArray, feet: list[int]) -> float:
        """How far (m) inside the support soles ``feet`` the model's COM falls, projected along ``up`` onto
        the plane of normal ``n`` through the first sole's centre (negative: outside)."""
        com = self._mass @ d.xipos / self._mass_sum
        o = d.site_xpos[self._sites[feet[0]]]
        along = float(up @ n)
        if along < 0.5:
            return -math.inf
        p = com - up * (float((com - o) @ n) / along)
        R = d.xmat[self._bodies[feet]].reshape(-1, 3, 3)
        c = d.site_xpos[self._sites[feet]]
        # the soles' corners (4 per sole), then in the first sole's plane axes
        corners = (c[:, None, :] + self._corner_x[None, :, None] * R[:, None, :, 0]
                   + self._corner_y[None, :, None] * R[:, None, :, 1]).reshape(-1, 3) - o  # fmt: skip
        axes = R[0][:, :2]
        return inside_convex(corners @ axes, (p - o) @ axes)

    def update(
        self, up_measured: ArrayLike, q_commanded: ArrayLike, gyro: ArrayLike | None = None
    ) -> tuple[float, float]:
        up = np.asarray(up_measured, dtype=np.float64)
        up = up / max(float(np.linalg.norm(up)), 1e-12)
        d = self._fk(q_commanded)
        normals, centres = self._soles(d)
        n = normals.sum(axis=0)
        n /= max(float(np.linalg.norm(n)), 1e-12)
        feet = [0, 1]
        if abs(float((centres[0] - centres[1]) @ n)) >= self.settings.double_support_m:
            feet = [int(np.argmin(centres @ up))]  # the soles apart: the robot stands on the lower one
            n = normals[feet[0]].copy()
        turn = math.inf if self._normal_prev is None else math.acos(min(max(float(n @ self._normal_prev), -1.0), 1.0))
        self._normal_prev = n
        rate = 0.0 if gyro is None else float(np.linalg.norm(np.asarray(gyro, dtype=np.float64)))
        if (
            turn > self._max_turn
            or rate * self.dt_s > self._max_turn
            or self._com_inside(d, up, n, feet) < self.settings.com_inside_m
        ):
            self.held += 1
            return float(self.rp[0]), float(self.rp[1])
        est = np.array(rotation_rp(up, n))
        self.rp = np.clip(self.rp + self._alpha * (est - self.rp), -self._limit, self._limit)
        return float(self.rp[0]), float(self.rp[1])
