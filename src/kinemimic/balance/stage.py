"""The balance stage's driver (paper §5): :class:`Balancer` keeps one robot statically balanced by its ankles.

For each frame, every other joint held at the imitated pose, it finds the COM (eq. 2) and the feet by forward
kinematics, sets V (eq. 3) from the segment between the feet to the COM (on one leg, from the support foot),
classes the pose by the side-fall test (eq. 4–6), corrects an unstable one as in Fig. 7 (V through the nearer
foot, the far leg shortened), adds the IMU's inclination (§5.4) and sets both ankles so each sole is normal to
V. The per-frame mathematics is compiled (:mod:`.kernel`); the features beyond the paper and the reasons for
each are in ``docs/balance.md``. Poses are rad in the profile's order, positions m in the robot frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from kinemimic._jit import plain
from kinemimic.balance import kernel as balance_kernel
from kinemimic.balance.records import balance_params, new_state
from kinemimic.balance.settings import BalanceSettings
from kinemimic.retarget.geometry import dot
from kinemimic.retarget.solver import Retargeter
from kinemimic.robot.model import RobotModel

FloatArray = NDArray[np.float64]

DOUBLE, LEFT, RIGHT = 0, 1, 2
SUPPORT_NAMES = ("double", "left", "right")


@dataclass(frozen=True)
class BalanceResult:
    """Per frame: balanced ``q`` (T, n), ``stability`` (T,) 0/1/2, ``com`` (T, 3) m robot frame, ``support``
    (T,) 0 double / 1 left / 2 right, ``v`` (T, 3) unit V, ``margin_m`` (T,) the model's COM-to-edge margin,
    ``shortened_m`` (T,) how much a leg was shortened, and the paper's angles ``alpha``, ``beta``, ``gamma``."""

    q: FloatArray
    stability: NDArray[np.int8]
    com: FloatArray
    support: NDArray[np.int8]
    v: FloatArray
    margin_m: FloatArray
    shortened_m: FloatArray
    alpha: FloatArray
    beta: FloatArray
    gamma: FloatArray


def smooth01(x: FloatArray) -> FloatArray:
    """0 below 0, 1 above 1, a smooth step between."""
    t = np.clip(x, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _angle(a: FloatArray, b: FloatArray) -> FloatArray:
    """Eq. (4): the angle between vectors (..., 3)."""
    c = dot(a, b) / np.maximum(np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1), 1e-12)
    return np.arccos(np.clip(c, -1.0, 1.0))


@dataclass
class BalanceState:
    """What the stage carries between frames: one :data:`~kinemimic.balance.records.STATE_DTYPE` record (the
    support phase, the handover weights, the support detection, the legs' drops and last command, the planted
    stance, the leg trust and the landing), in an array of one that the compiled code writes to."""

    record: NDArray[np.void] = field(default_factory=new_state)

    @property
    def support(self) -> int:
        """0 double, 1 left, 2 right."""
        return int(self.record[0]["support"])


class Balancer:
    """The ankle strategy for one robot; ``run`` takes a whole sequence or one frame (with a state)."""

    def __init__(self, robot: RobotModel, retargeter: Retargeter, settings: BalanceSettings | None = None) -> None:
        self.robot = robot
        self.rt = retargeter
        self.settings = settings or BalanceSettings()
        self.legs = retargeter.legs
        # anchors we need: hip pitch and ankle pitch, both sides
        self._anchor_joints = np.array(
            [self.legs["l"].idx[2], self.legs["l"].idx[4], self.legs["r"].idx[2], self.legs["r"].idx[4]]
        )
        #: the same anchors as the model's joint ids, for the compiled forward kinematics
        self.anchor_ids = np.asarray(robot.joint_ids, np.int64)[self._anchor_joints]
        com0 = robot.com(robot.standing_q)
        sole = robot.rest.site["l_sole"]
        self.com_height_m = float(com0[2] - sole[2])
        r = self.settings.model.ball_radius_m
        self.ball_radius_m = float(r if r is not None else self.com_height_m * np.tan(robot.backlash_rad))
        #: the settings and the legs' rest geometry as the kernel reads them
        self.params = balance_params(
            self.settings,
            retargeter.leg_geometry,
            ball_radius_m=self.ball_radius_m,
            sole_half_length_m=robot.sole_half_length_m,
            sole_half_width_m=robot.sole_half_width_m,
            standing_q=robot.standing_q,
            fk=robot.fk_params,
            anc_ids=self.anchor_ids,
            ankle_offset=self._ankle_offsets(),
        )
        #: the same as plain tuples, as the compiled code takes them (``kinemimic._jit.plain``)
        self.params_plain = plain(self.params)

    def _ankle_offsets(self) -> FloatArray:
        """Per leg (2, 3) m, in the rest pose: from the ankle pitch anchor to the nearest point of the ankle
        roll axis on the pitch axis (the ankle's centre, fixed in the foot). The balance stage places and
        levels the feet by these points: a robot whose ankle axes do not cross at the pitch anchor (the OP3's
        cross 19 mm from it along the pitch axis) would otherwise hold a swing foot a few mm into the floor
        once its ankles roll."""
        robot = self.robot
        d = robot.kinematics(np.zeros(robot.n))
        out = np.zeros((2, 3))
        for k, side in enumerate(("l", "r")):
            jp, jr = (int(robot.joint_ids[self.legs[side].idx[i]]) for i in (4, 5))
            a, b = d.xaxis[jp] / np.linalg.norm(d.xaxis[jp]), d.xaxis[jr] / np.linalg.norm(d.xaxis[jr])
            w = d.xanchor[jr] - d.xanchor[jp]
            ab = float(a @ b)
            if 1.0 - ab * ab < 1e-9:  # parallel axes: no single centre
                continue
            s = (float(w @ a) - float(w @ b) * ab) / (1.0 - ab * ab)
            out[k] = s * a if abs(s) > 1e-9 else 0.0
        return out

    # ---------------------------------------------------------------------------------------------- support

    def run(
        self,
        q: FloatArray,
        t: FloatArray,
        heights: FloatArray | None = None,
        imu_rp: FloatArray | None = None,
        state: BalanceState | None = None,
    ) -> BalanceResult:
        """Balance joint angles ``q`` (T, n) at times ``t`` (T,); ``heights`` (T, 2) the operator's ankle heights
        (left, right) for single-leg detection; ``imu_rp`` (T, 2) measured inclination roll, pitch (rad)."""
        if not self.settings.enabled:
            return self._pass_through(q)
        q = np.array(q, dtype=np.float64, copy=True)
        T = q.shape[0]
        com, anc = self.robot.com_and_anchors(q, self._anchor_joints)
        st = state if state is not None else BalanceState()
        heights = np.zeros((T, 2)) if heights is None else np.ascontiguousarray(heights, dtype=np.float64)
        has_imu = imu_rp is not None
        imu = np.ascontiguousarray(imu_rp, dtype=np.float64).reshape(T, 2) if has_imu else np.zeros((T, 2))
        out = {k: np.empty(T) for k in ("margin", "short", "alpha", "beta", "gamma")}
        stab = np.empty(T, np.int8)
        sup = np.empty(T, np.int8)
        v = np.empty((T, 3))
        balance_kernel.balance_frames(
            q, np.ascontiguousarray(t, dtype=np.float64), heights, imu, has_imu, com, anc, st.record, self.params_plain,
            stab, sup, v, out["margin"], out["short"], out["alpha"], out["beta"], out["gamma"],
        )  # fmt: skip
        return BalanceResult(q, stab, com, sup, v, out["margin"], out["short"], out["alpha"], out["beta"],
                             out["gamma"])  # fmt: skip

    def _pass_through(self, q: FloatArray) -> BalanceResult:
        """The stage switched off: feet flat in the pelvis frame, the COM and the model's margin still reported."""
        q = np.array(q, dtype=np.float64, copy=True)
        T = q.shape[0]
        com, anc = self.robot.com_and_anchors(q, self._anchor_joints)
        up = np.broadcast_to(np.array([0.0, 0.0, 1.0]), (T, 3))
        for s in ("l", "r"):
            ax = self.legs[s]
            q[:, ax.idx[4:6]] = self.rt.ankles_for_up(s, q[:, ax.idx[:4]], up)
        z = np.zeros(T)
        margin = self._margin(com, anc[:, 1], anc[:, 3], up, np.zeros(T, np.int8))
        zi = np.zeros(T, np.int8)
        return BalanceResult(q, zi, com, zi, np.asarray(up), margin, z, z, z, z)

    def _margin(
        self, com: FloatArray, a_l: FloatArray, a_r: FloatArray, v: FloatArray, support: NDArray[np.integer]
    ) -> FloatArray:
        """Distance (T,) m from the COM's projection along V to the nearest edge of the model's support area
        (negative outside): the segment between the feet widened by the soles."""
        hl, hw = self.robot.sole_half_length_m, self.robot.sole_half_width_m
        line = a_r - a_l
        Lsq = np.maximum(dot(line, line), 1e-12)
        rel = com - a_l
        rel = rel - v * dot(rel, v)[:, None]  # projected onto the ground plane
        lam = dot(rel, line) / Lsq
        L = np.sqrt(Lsq)
        along = np.minimum(lam * L + hw, (1 - lam) * L + hw)
        perp = np.linalg.norm(rel - lam[:, None] * line, axis=-1)
        double = np.minimum(along, hl - perp)
        rel_l = com - a_l
        rel_l = rel_l - v * dot(rel_l, v)[:, None]
        rel_r = com - a_r
        rel_r = rel_r - v * dot(rel_r, v)[:, None]
        single_l = min(hl, hw) - np.linalg.norm(rel_l, axis=-1)
        single_r = min(hl, hw) - np.linalg.norm(rel_r, axis=-1)
        return np.where(support == LEFT, single_l, np.where(support == RIGHT, single_r, double))
