"""The robot in MuJoCo physics, commanded like hobby position servos: targets at 50 Hz, no feedback, a
per-run backlash offset per joint drawn from a seed, torque limits from the model's actuators.

A fall is a body other than the feet touching the floor, a torso height under 60% of what the commanded pose
stands at (standing height for a standing pose), or a torso tilted more than 45° beyond what the commanded pose
itself asks for when standing flat on its support foot: a bow of 40° or a crouch is a pose, not a fall. The
plain "tilt over 45°" count is reported as well. The COM margin is the signed
distance (m, negative outside) from the COM's ground projection to the support polygon, built from the sole
corners within a few millimetres of the floor (steadier than contact points, which flicker as feet chatter).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from kinemimic.motion import Motion
from kinemimic.robot.model import RobotModel

FloatArray = NDArray[np.float64]

CONTROL_DT = 0.02
FALL_TILT_RAD = np.deg2rad(45.0)
FALL_HEIGHT_FRACTION = 0.6
NEAR_FLOOR_M = 0.004


def _hull(points: FloatArray) -> FloatArray:
    """Convex hull (k, 2) counter-clockwise of 2-D points (monotone chain; plain floats: a few points a tick)."""
    pts = sorted({(x, y) for x, y in np.round(np.asarray(points, dtype=np.float64)[:, :2], 9).tolist()})
    if len(pts) <= 2:
        return np.array(pts, dtype=np.float64).reshape(-1, 2)

    def half(seq: list[tuple[float, float]]) -> list[tuple[float, float]]:
        out: list[tuple[float, float]] = []
        for p in seq:
            while len(out) >= 2:
                a, b = out[-2], out[-1]
                if (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]) > 1e-12:
                    break
                out.pop()
            out.append(p)
        return out

    lower = half(pts)
    upper = half(pts[::-1])
    return np.array(lower[:-1] + upper[:-1], dtype=np.float64)


def signed_distance(point: FloatArray, hull: FloatArray) -> float:
    """Signed distance (m) of a 2-D point to a convex polygon (positive inside)."""
    if len(hull) == 0:
        return -np.inf
    if len(hull) == 1:
        return -float(np.linalg.norm(point - hull[0]))
    px, py = float(point[0]), float(point[1])
    verts = np.asarray(hull, dtype=np.float64).tolist()
    k = len(verts)
    d = math.inf
    inside = True
    for i in range(k):  # plain floats: a hull has a few vertices, and this runs every tick
        ax, ay = verts[i]
        bx, by = verts[(i + 1) % k]
        abx, aby, apx, apy = bx - ax, by - ay, px - ax, py - ay
        t = min(max((apx * abx + apy * aby) / max(abx * abx + aby * aby, 1e-12), 0.0), 1.0)
        ex, ey = apx - t * abx, apy - t * aby
        d = min(d, math.sqrt(ex * ex + ey * ey))
        inside = inside and abx * apy - aby * apx >= -1e-12
    if k == 2:
        return -d
    return d if inside else -d


@dataclass
class SimReport:
    """What happened: ``fell`` and when, the COM margin over time, foot slip, the motion's stability states."""

    fell: bool
    fall_time_s: float | None
    duration_s: float
    t: FloatArray
    com_margin_m: FloatArray
    tilt_rad: FloatArray
    height_m: FloatArray
    foot_slip_m: float
    stability_counts: dict[str, int] = field(default_factory=dict)
    seed: int = 0
    ticks_tilt_over_45: int = 0

    def summary(self) -> dict[str, Any]:
        m = self.com_margin_m[np.isfinite(self.com_margin_m)]
        return {
            "fell": self.fell,
            "fall_time_s": self.fall_time_s,
            "duration_s": round(self.duration_s, 3),
            "com_margin_m": {
                "min": float(m.min()) if len(m) else None,
                "p5": float(np.percentile(m, 5)) if len(m) else None,
                "median": float(np.median(m)) if len(m) else None,
            },
            "max_tilt_deg": float(np.rad2deg(self.tilt_rad.max())) if len(self.tilt_rad) else 0.0,
            "foot_slip_m": round(self.foot_slip_m, 4),
            "ticks_tilt_over_45": self.ticks_tilt_over_45,
            "stability": self.stability_counts,
            "seed": self.seed,
        }


class Simulation:
    """A robot standing on the floor of its scene, driven by position targets at 50 Hz."""

    def __init__(self, robot: RobotModel, seed: int = 0, backlash: bool = True) -> None:
        self.robot = robot
        self.model = robot.model
        self.data = mujoco.MjData(self.model)
        rng = np.random.default_rng(seed)
        b = robot.backlash_rad if backlash else 0.0
        self.backlash_rad = rng.uniform(-b, b, robot.n)
        self.seed = seed
        self.substeps = max(1, int(round(CONTROL_DT / self.model.opt.timestep)))
        self._sole_geoms = self._find_sole_geoms()
        self._sole_geoms_arr = np.asarray(self._sole_geoms, dtype=np.int64)
        self._corner_signs = np.array([[sx, sy, -1.0] for sx in (-1, 1) for sy in (-1, 1)])
        m = self.model
        foot_bodies = {int(m.geom_bodyid[g]) for g in self._sole_geoms}
        self._floor_geoms = {g for g in range(m.ngeom) if m.geom_bodyid[g] == 0}
        self._body_geoms = {g for g in range(m.ngeom) if m.geom_bodyid[g] not in foot_bodies | {0}}
        self._is_floor = np.isin(np.arange(m.ngeom), list(self._floor_geoms))
        self._is_body = np.isin(np.arange(m.ngeom), list(self._body_geoms))
        self._sole_body = {k: int(m.site_bodyid[robot.sites[k]]) for k in ("l_sole", "r_sole")}
        self.intended_tilt = 0.0
        self.intended_height: float | None = None
        self.reset()

    def _find_sole_geoms(self) -> list[int]:
        m = self.model
        out = []
        for key in ("l_sole", "r_sole"):
            body = m.site_bodyid[self.robot.sites[key]]
            bodies = {int(body)} | {b for b in range(m.nbody) if m.body_parentid[b] == body}
            out += [
                g for g in range(m.ngeom) if m.geom_bodyid[g] in bodies and m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX
            ]
        return out

    def reset(self, q: FloatArray | None = None) -> None:
        """Stand the robot at ``q`` (default: its standing pose) with the lowest sole on the floor."""
        q = self.robot.standing_q if q is None else np.asarray(q, dtype=np.float64)
        d = self.data
        mujoco.mj_resetData(self.model, d)
        d.qpos[:] = self.robot.qpos(q)
        mujoco.mj_kinematics(self.model, d)
        lowest = min(self._corners()[:, 2].min(), 0.0) if self._sole_geoms else 0.0
        a = self.robot.root_joint_qpos
        if a is not None:
            d.qpos[a + 2] = -lowest + 0.0005 if lowest < 0 else d.qpos[a + 2] - self._corners()[:, 2].min() + 0.0005
        mujoco.mj_forward(self.model, d)
        d.ctrl[self.robot.actuator_index] = q + self.backlash_rad
        self.standing_height = float(d.xpos[self.robot.root_body][2])
        self.time = 0.0

    def _corners(self) -> FloatArray:
        """The bottom corners (4 per sole box) in the world frame, (4 k, 3)."""
        if not self._sole_geoms:
            return np.zeros((0, 3))
        m, d = self.model, self.data
        g = self._sole_geoms_arr
        local = self._corner_signs[None, :, :] * m.geom_size[g][:, None, :]  # (k, 4, 3)
        R = d.geom_xmat[g].reshape(-1, 3, 3)
        return (d.geom_xpos[g][:, None, :] + np.einsum("gcj,gij->gci", local, R)).reshape(-1, 3)

    def command(self, q: FloatArray) -> None:
        """Servo targets ``q`` (n,) rad; each servo settles off by its backlash offset."""
        self.data.ctrl[self.robot.actuator_index] = np.clip(
            np.asarray(q) + self.backlash_rad, self.robot.lower_rad, self.robot.upper_rad
        )

    def advance(self, seconds: float = CONTROL_DT) -> None:
        n = max(1, int(round(seconds / self.model.opt.timestep)))
        mujoco.mj_step(self.model, self.data, nstep=n)
        self.time += n * self.model.opt.timestep

    # ---------------------------------------------------------------------------------------------- state

    def tilt(self) -> float:
        """Angle (rad) between the torso's up axis and the world's."""
        R = self.data.xmat[self.robot.root_body].reshape(3, 3)
        return float(np.arccos(np.clip(R[2, 2], -1.0, 1.0)))

    def height(self) -> float:
        return float(self.data.xpos[self.robot.root_body][2])

    def body_on_floor(self) -> bool:
        """True when a geom other than the feet touches the floor."""
        d = self.data
        if d.ncon == 0:
            return False
        g = d.contact.geom[: d.ncon]  # (ncon, 2), one array read rather than a struct per contact
        floor, body = self._is_floor[g], self._is_body[g]
        return bool(np.any((floor[:, 0] & body[:, 1]) | (floor[:, 1] & body[:, 0])))

    def set_intended_tilt(self, q: FloatArray) -> None:
        """The torso tilt (rad) and height (m) that pose ``q`` implies with its lower sole flat on the floor."""
        d = self.robot.kinematics(q)
        soles = {k: d.xmat[b].reshape(3, 3) for k, b in self._sole_body.items()}
        zs = {k: d.site_xpos[self.robot.sites[k]][2] for k in soles}
        low = min(zs, key=zs.get)  # type: ignore[arg-type]
        n = soles[low][:, 2]
        self.intended_tilt = float(np.arccos(np.clip(n[2], -1.0, 1.0)))
        root = d.xpos[self.robot.root_body]
        self.intended_height = float((root - d.site_xpos[self.robot.sites[low]]) @ n)

    def fallen(self) -> bool:
        ref = self.standing_height if self.intended_height is None else min(self.intended_height, self.standing_height)
        return (
            self.tilt() - self.intended_tilt > FALL_TILT_RAD
            or self.height() < FALL_HEIGHT_FRACTION * ref
            or self.body_on_floor()
        )

    def com(self) -> FloatArray:
        return self.data.subtree_com[self.robot.root_body].copy()

    def com_margin(self) -> float:
        """Signed distance (m) from the COM's projection along gravity onto the floor to the support polygon."""
        c = self._corners()
        near = c[c[:, 2] < NEAR_FLOOR_M]
        if len(near) == 0:
            return -np.inf
        com = self.com()
        g = self.model.opt.gravity
        proj = com[:2] - g[:2] * (com[2] / g[2]) if g[2] < 0 else com[:2]
        return signed_distance(proj, _hull(near[:, :2]))

    def sole_positions(self) -> FloatArray:
        d = self.data
        return d.site_xpos[[self.robot.sites["l_sole"], self.robot.sites["r_sole"]]].copy()

    def imu_up(self) -> FloatArray:
        """The world's up (3,) in the torso frame as the simulated IMU's accelerometer measures it at rest: the
        direction against gravity (a tilted gravity stands for a tilted floor)."""
        R = self.data.xmat[self.robot.root_body].reshape(3, 3)
        g = np.asarray(self.model.opt.gravity, dtype=np.float64)
        return R.T @ (-g / max(float(np.linalg.norm(g)), 1e-12))

    def gyro(self) -> FloatArray:
        """The torso's angular velocity (3,) rad/s in its own frame, as the simulated IMU's gyroscope measures it."""
        out = np.zeros(6)
        mujoco.mj_objectVelocity(self.model, self.data, mujoco.mjtObj.mjOBJ_BODY, self.robot.root_body, out, 1)
        return out[:3].copy()

    def imu_inclination(self) -> tuple[float, float]:
        """Roll and pitch (rad) of the torso from the simulated IMU (its orientation sensor)."""
        R = self.data.xmat[self.robot.root_body].reshape(3, 3)
        up = R.T @ np.array([0.0, 0.0, 1.0])  # world up in the torso frame
        return float(np.arctan2(up[1], up[2])), float(-np.arctan2(up[0], up[2]))


@dataclass
class Replay:
    """What :func:`replay` measured, per control tick (s, m, rad): ``t``, ``com_margin_m``, ``tilt_rad``,
    ``height_m`` up to the fall, ``fall_time_s`` (None: it stood), ``foot_slip_m`` and ``ticks_tilt_over_45``."""

    t: FloatArray
    com_margin_m: FloatArray
    tilt_rad: FloatArray
    height_m: FloatArray
    fall_time_s: float | None
    foot_slip_m: float
    ticks_tilt_over_45: int


def replay(
    sim: Simulation,
    q_first: FloatArray,
    ticks: int,
    command: Callable[[int, float], FloatArray],
    settle_s: float = 1.0,
    frame_callback: Any = None,
) -> Replay:
    """The physics replay loop: ramp from standing to ``q_first`` over ``settle_s``, then at each of ``ticks``
    control ticks (50 Hz) command ``command(k, t_k)`` (rad), step the physics and measure, until the robot
    falls. ``frame_callback(sim, t)`` is called after each tick (rendering)."""
    robot = sim.robot
    n_settle = int(round(settle_s / CONTROL_DT))
    for k in range(n_settle):
        w = 0.5 - 0.5 * np.cos(np.pi * (k + 1) / n_settle)
        sim.command((1 - w) * robot.standing_q + w * q_first)
        sim.advance()
    t = np.arange(ticks) * CONTROL_DT
    margin = np.full(ticks, np.nan)
    tilt = np.zeros(ticks)
    height = np.zeros(ticks)
    fall_time = None
    slip = 0.0
    prev_soles = sim.sole_positions()
    over45 = 0
    for k in range(ticks):
        qk = command(k, float(t[k]))
        sim.command(qk)
        if k % 5 == 0:
            sim.set_intended_tilt(qk)
        sim.advance()
        over45 += int(sim.tilt() > FALL_TILT_RAD)
        margin[k] = sim.com_margin()
        tilt[k] = sim.tilt()
        height[k] = sim.height()
        soles = sim.sole_positions()
        on_floor = soles[:, 2] < 0.006
        step = np.linalg.norm((soles - prev_soles)[:, :2], axis=1)
        slip += float(step[on_floor & (prev_soles[:, 2] < 0.006)].sum())
        prev_soles = soles
        if frame_callback is not None:
            frame_callback(sim, float(t[k]))
        if fall_time is None and sim.fallen():
            fall_time = float(t[k])
            margin, tilt, height, t = margin[: k + 1], tilt[: k + 1], height[: k + 1], t[: k + 1]
            break
    return Replay(t, margin, tilt, height, fall_time, slip, over45)


def simulate_motion(
    motion: Motion,
    robot: RobotModel,
    seed: int = 0,
    settle_s: float = 1.0,
    frame_callback: Any = None,
    backlash: bool = True,
) -> SimReport:
    """Replay ``motion`` in physics: ramp from standing to its first pose over ``settle_s``, then command its
    frames at 50 Hz (interpolated). ``frame_callback(sim, t)`` is called after each control tick (rendering)."""
    if motion.joint_names != robot.joint_names:
        raise ValueError(f"motion is for joints of {motion.robot!r}, not {robot.name!r}")
    sim = Simulation(robot, seed=seed, backlash=backlash)
    ticks = int(np.floor(motion.duration_s / CONTROL_DT)) + 1
    t0 = motion.t[0]
    r = replay(sim, motion.q[0], ticks, lambda k, tk: motion.sample(t0 + tk), settle_s, frame_callback)
    counts = {name: int(np.sum(motion.stability == i)) for i, name in enumerate(("stable", "limit", "corrected"))}
    return SimReport(
        fell=r.fall_time_s is not None,
        fall_time_s=r.fall_time_s,
        duration_s=float(motion.duration_s),
        t=r.t,
        com_margin_m=r.com_margin_m,
        tilt_rad=r.tilt_rad,
        height_m=r.height_m,
        foot_slip_m=r.foot_slip_m,
        stability_counts=counts,
        seed=seed,
        ticks_tilt_over_45=r.ticks_tilt_over_45,
    )
