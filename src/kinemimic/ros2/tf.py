"""The robot's frames for ROS 2: every body's pose by MuJoCo forward kinematics, placed on the floor.

Frame tree (names are the MJCF's body names; the floor frame is :data:`FLOOR_FRAME`)::

    world ─► <root body> (pelvis, base_link, ...) ─► child bodies ... ─► sites (l_hand, r_hand, l_sole, ...)

The robot stands as the pose asks: its lower sole (in the robot frame of :mod:`kinemimic.robot.model`, the
root body's) lies flat on the floor (z = 0), under where it is in the robot frame, with its heading kept; the
root body's transform in the floor frame carries that placement (the balance stage tilts the robot on its
ankles, so the root is upright only where the soles are level with it). Each other body's transform is given
in its parent body's frame (what ``/tf`` carries); the profile's sites (``l_hand``, ``r_sole``, ...) are fixed
child frames of their bodies (``/tf_static``).

Support and margin are the kinematic ones of the pose on the floor: the lower sole is down, the other when
all its corners are within :data:`SUPPORT_TOLERANCE_M` of the floor; the margin (m, positive inside) is the
distance from the COM's vertical projection to the edge of the convex hull of the down soles (rectangles of
the profile's sole half length and width around the sole sites).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import NDArray

from kinemimic.robot.model import RobotModel

FloatArray = NDArray[np.float64]

FLOOR_FRAME = "world"
SUPPORT_TOLERANCE_M = 0.005
DOUBLE, LEFT, RIGHT = 0, 1, 2
SUPPORT_NAMES = ("double", "left", "right")


def quat_mul(a: FloatArray, b: FloatArray) -> FloatArray:
    """Hamilton products of quaternions (..., 4) w x y z."""
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def quat_conj(q: FloatArray) -> FloatArray:
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def _hull(points: FloatArray) -> FloatArray:
    """Convex hull (k, 2), counter-clockwise, of 2-D points (monotone chain)."""
    pts = sorted({(round(float(x), 9), round(float(y), 9)) for x, y in points})
    if len(pts) <= 2:
        return np.array(pts, dtype=np.float64).reshape(-1, 2)

    def cross(o: tuple[float, float], a: tuple[float, float], b: tuple[float, float]) -> float:
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list[tuple[float, float]] = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    upper: list[tuple[float, float]] = []
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1], dtype=np.float64)


def _signed_distance(p: FloatArray, hull: FloatArray) -> float:
    """Distance (m) from 2-D point ``p`` to the polygon's edge, positive inside."""
    a = hull
    b = np.roll(hull, -1, axis=0)
    ab = b - a
    ap = p - a
    s = np.clip(np.sum(ap * ab, 1) / np.maximum(np.sum(ab * ab, 1), 1e-18), 0.0, 1.0)
    d = float(np.linalg.norm(ap - s[:, None] * ab, axis=1).min())
    inside = len(hull) >= 3 and bool(np.all(ab[:, 0] * ap[:, 1] - ab[:, 1] * ap[:, 0] >= 0))
    return d if inside else -d


@dataclass(frozen=True)
class FramePoses:
    """One pose of the robot on the floor.

    ``translation`` (B, 3) m and ``rotation`` (B, 4) w x y z of each body frame in its parent's frame (the
    order and names of :attr:`RobotFrames.frames`); ``base_height_m`` the root's origin above the floor; ``com_floor``
    (3,) m; ``support`` 0 double / 1 left / 2 right; ``margin_m``; ``polygon`` (k, 2) m the support hull in the
    floor frame (z = 0)."""

    translation: FloatArray
    rotation: FloatArray
    base_height_m: float
    com_floor: FloatArray
    support: int
    margin_m: float
    polygon: FloatArray


class RobotFrames:
    """Forward kinematics of every body of ``robot`` (its own ``MjData``, so one instance per thread)."""

    def __init__(self, robot: RobotModel, floor_frame: str = FLOOR_FRAME) -> None:
        self.robot = robot
        m = robot.model
        self.floor_frame = floor_frame
        self._data = mujoco.MjData(m)
        root = int(robot.root_body)
        names: dict[int, str] = {0: floor_frame}
        bodies: list[int] = []
        for b in range(1, m.nbody):
            # the root's subtree only (a scene's other bodies are not the robot)
            a = b
            while a not in (0, root):
                a = int(m.body_parentid[a])
            if a != root:
                continue
            bodies.append(b)
            names[b] = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) or f"body_{b}"
        self.body_ids = np.array(bodies, np.int64)
        self.parent_ids = np.array([0 if b == root else int(m.body_parentid[b]) for b in bodies], np.int64)
        #: (child, parent) frame names of the bodies, root first (tree order)
        self.frames: tuple[tuple[str, str], ...] = tuple(
            (names[b], names[int(p)]) for b, p in zip(bodies, self.parent_ids, strict=True)
        )
        self.root_frame = names[root]
        taken = set(names.values())
        #: the profile's sites as fixed frames: (frame name, parent body frame, translation (3,), rotation (4,))
        sites: list[tuple[str, str, FloatArray, FloatArray]] = []
        for key, sid in robot.sites.items():
            body = int(m.site_bodyid[sid])
            if body not in names or body == 0:
                continue
            name = key if key not in taken else f"site_{key}"
            taken.add(name)
            sites.append((name, names[body], np.array(m.site_pos[sid], np.float64), np.array(m.site_quat[sid])))
        self.sites = tuple(sites)
        self._sole_ids = (robot.sites["l_sole"], robot.sites["r_sole"])
        hl, hw = robot.sole_half_length_m, robot.sole_half_width_m
        self._corners = np.array([[sx * hl, sy * hw, 0.0] for sx in (-1, 1) for sy in (-1, 1)])
        self._mass = np.asarray(m.body_mass, np.float64)

    def poses(self, q_rad: FloatArray) -> FramePoses:
        """The bodies' transforms, COM, support and margin at joint angles ``q_rad`` (n,) rad."""
        r, d = self.robot, self._data
        d.qpos[:] = r.qpos(np.asarray(q_rad, np.float64))
        mujoco.mj_kinematics(r.model, d)  # the robot frame: the root at the origin, upright
        sole_p = d.site_xpos[list(self._sole_ids)]
        low = int(np.argmin(sole_p[:, 2]))
        R_rs = d.site_xmat[self._sole_ids[low]].reshape(3, 3)
        yaw = float(np.arctan2(R_rs[1, 0], R_rs[0, 0]))
        c, s_ = np.cos(yaw), np.sin(yaw)
        R_ws = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])  # the sole flat, its heading kept
        R_wr = R_ws @ R_rs.T
        p_wr = np.array([sole_p[low, 0], sole_p[low, 1], 0.0]) - R_wr @ sole_p[low]
        b, p = self.body_ids, self.parent_ids
        xquat = d.xquat.copy()
        rel = d.xpos[b] - d.xpos[p]
        trans = np.einsum("bji,bj->bi", d.xmat[p].reshape(-1, 3, 3), rel)  # R_parent^T (x_b - x_parent)
        rot = quat_mul(quat_conj(xquat[p]), xquat[b])
        root = p == 0  # the root in the floor frame
        q_wr = np.empty(4)
        mujoco.mju_mat2Quat(q_wr, R_wr.reshape(-1))
        trans[root] = R_wr @ d.xpos[b[root]][0] + p_wr
        rot[root] = quat_mul(q_wr, xquat[b[root]][0])
        rot /= np.linalg.norm(rot, axis=1, keepdims=True)
        com_r = (self._mass[:, None] * d.xipos).sum(0) / self._mass.sum()
        com = R_wr @ com_r + p_wr
        down = []
        pts = []
        for k, sid in enumerate(self._sole_ids):
            corners = (d.site_xpos[sid] + self._corners @ d.site_xmat[sid].reshape(3, 3).T) @ R_wr.T + p_wr
            if k == low or corners[:, 2].max() <= SUPPORT_TOLERANCE_M:
                down.append(k)
                pts.append(corners[:, :2])
        support = DOUBLE if len(down) == 2 else (LEFT if down == [0] else RIGHT)
        hull = _hull(np.concatenate(pts))
        margin = _signed_distance(com[:2], hull)
        return FramePoses(trans, rot, float(p_wr[2]), com, support, margin, hull)
