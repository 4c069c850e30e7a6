"""The paper's closed-form inverse kinematics per chain section (§4.1–4.5), for any robot with the roles.

Chain sections, each solved from the robot's own joint axes (read from the MJCF at q = 0), so signs and axis
conventions of a robot never appear in code:

- **arm** (§4.1): the shoulder section (pitch, roll) maps the robot's rest upper-arm direction onto the
  operator's (Paden–Kahan subproblem 2: two solution branches); the elbow then takes the forearm direction
  projected onto its bending plane (subproblem 1), which is the best a 3-DOF arm can do for a 4-DOF human
  arm with the upper arm matched. Where the arm is bent, a second candidate matches the arm's plane instead
  (elbow axis along the operator's upper-arm × forearm normal, forearm exact) and is taken when its error is
  the smaller. The elbow bends past straight both ways, so the projection never hits a dead zone. Near the
  shoulder's singularity (upper arm along the pitch axis, where the pitch is free) the pitch is
  chosen to put the forearm in the elbow's plane instead. When a joint reaches its limit the arm switches to
  the other branch, with hysteresis.
- **trunk** (§4.2): roll between the hip frame and the shoulder line.
- **neck** (§4.2): the robot looks at the operator's head, triangulated from where the robot stands relative
  to the sensor (face to face); in show mode the robot faces the audience and copies the head's forward lean.
- **leg** (§4.3): hip (yaw, roll, pitch) from the hip→heel direction and the leg plane's normal; the knee by
  the law of cosines from the hip–heel distance as a fraction of the leg's length; the toe neutral. The
  hip→heel line is drawn with the robot's thigh and shank lengths along the operator's thigh and shank, so
  the segments come out in the operator's directions whatever the proportions; a knee bent backwards
  (hyperextended, which a one-way knee cannot copy) is taken as straight.
- **ankles**: feet flat on the pelvis's ground plane here; the balance stage (§5) sets them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from kinemimic._jit import plain
from kinemimic.errors import RobotProfileError
from kinemimic.retarget import kernel
from kinemimic.retarget.geometry import cross, dot, normalize, rotate
from kinemimic.retarget.human import mirror_positions
from kinemimic.robot.model import RobotModel

FloatArray = NDArray[np.float64]

#: Robot frame expressed in the camera frame when the robot faces the operator (x_r = +z_cam, y_r = +x_cam,
#: z_r = +y_cam): columns are the robot's axes.
#: A standing skeleton in the camera frame (m), for warming the kernel up.
_T_POSE = np.array(
    [
        [0, 0, 2.5],
        [0, 0.1, 2.5],
        [0, 0.45, 2.5],
        [0, 0.6, 2.5],
        [-0.18, 0.42, 2.5],
        [-0.2, 0.15, 2.5],
        [-0.2, -0.1, 2.5],
        [-0.2, -0.17, 2.5],
        [0.18, 0.42, 2.5],
        [0.2, 0.15, 2.5],
        [0.2, -0.1, 2.5],
        [0.2, -0.17, 2.5],
        [-0.09, -0.06, 2.5],
        [-0.09, -0.46, 2.5],
        [-0.09, -0.86, 2.5],
        [-0.09, -0.9, 2.4],
        [0.09, -0.06, 2.5],
        [0.09, -0.46, 2.5],
        [0.09, -0.86, 2.5],
        [0.09, -0.9, 2.4],
    ],
    dtype=np.float64,
)

R_CAM_ROBOT_FACING = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])


@dataclass(frozen=True)
class RetargetSettings:
    """Settings of the closed-form retargeting.

    ``mode`` "show" (robot and operator face the same way) or "mirror" (face to face).
    ``branch_hysteresis_deg``: how far past a limit the current arm branch may go before switching.
    ``robot_eyes_cam_m``: where the robot's eyes are in the camera frame, for the face-to-face gaze (default:
    on the floor just in front of a sensor standing at about 0.8 m).
    ``leg_pitch_bias_deg``: forward rotation of the legs undoing the sensor's thighs-behind-trunk bias.
    """

    mode: str = "show"
    branch_hysteresis_deg: float = 8.0
    robot_eyes_cam_m: tuple[float, float, float] = (0.0, -0.45, 0.35)
    leg_pitch_bias_deg: float = 0.0
    max_head_lean_deg: float = 30.0


@dataclass
class RetargetState:
    """What the retargeting carries between frames: the current branch of each arm."""

    branch: dict[str, int] = field(default_factory=dict)


@dataclass(frozen=True)
class RetargetResult:
    """Joint angles ``q`` (T, n) rad (unclamped, in the wrapped ranges), arm ``branch`` (T, 2), and how far
    each frame's solution lies outside the limits, ``limit_excess`` (T, n) rad."""

    q: FloatArray
    branch: NDArray[np.int8]
    limit_excess: FloatArray


class _Axes:
    """Rest geometry of one chain section, in the robot (root) frame at q = 0."""

    def __init__(self, robot: RobotModel, roles: tuple[str, ...]) -> None:
        idx = [robot.role(r) for r in roles]
        if any(i is None for i in idx):
            raise RobotProfileError(
                f"{robot.name}: missing role(s) {[r for r, i in zip(roles, idx, strict=True) if i is None]}"
            )
        self.idx = np.asarray(idx, dtype=np.int64)
        self.w = robot.rest.axis[self.idx]
        self.anchor = robot.rest.anchor[self.idx]
        self.lo = robot.lower_rad[self.idx]
        self.hi = robot.upper_rad[self.idx]


class Retargeter:
    """Closed-form retargeting of skeleton sequences onto one robot. Vectorised over frames."""

    def __init__(self, robot: RobotModel, settings: RetargetSettings | None = None) -> None:
        self.robot = robot
        self.settings = settings or RetargetSettings()
        rest = robot.rest
        self.arms: dict[str, _Axes] = {}
        self.arm_u0: dict[str, FloatArray] = {}
        self.arm_f0: dict[str, FloatArray] = {}
        for s in ("l", "r"):
            ax = _Axes(robot, (f"{s}_shoulder_pitch", f"{s}_shoulder_roll", f"{s}_elbow"))
            self.arms[s] = ax
            self.arm_u0[s] = normalize(ax.anchor[2] - ax.anchor[1])
            self.arm_f0[s] = normalize(rest.site[f"{s}_hand"] - ax.anchor[2])
        self.legs: dict[str, _Axes] = {}
        self.leg_geo: dict[str, dict[str, FloatArray | float]] = {}
        for s in ("l", "r"):
            ax = _Axes(
                robot,
                tuple(f"{s}_{j}" for j in ("hip_yaw", "hip_roll", "hip_pitch", "knee", "ankle_pitch", "ankle_roll")),
            )
            self.legs[s] = ax
            hip_p, knee_p, ankle_p = ax.anchor[2], ax.anchor[3], ax.anchor[4]
            t0, s0 = knee_p - hip_p, ankle_p - knee_p
            L1, L2 = float(np.linalg.norm(t0)), float(np.linalg.norm(s0))
            k = ax.w[3]
            if abs(abs(dot(normalize(k), normalize(ax.w[2]))) - 1.0) > 1e-6:
                raise RobotProfileError(f"{robot.name}: {s}_knee axis must be parallel to {s}_hip_pitch axis")
            flex = np.sign(0.5 * (ax.lo[3] + ax.hi[3])) or 1.0
            n0 = normalize(cross(normalize(t0), rotate(k, np.float64(flex * 0.5), normalize(s0))))
            sole_up = np.array([0.0, 0.0, 1.0])
            self.leg_geo[s] = dict(t0=normalize(t0), s0=normalize(s0), L1=L1, L2=L2, n0=n0, sole_up=sole_up)
        self.trunk = robot.role("trunk_roll")
        self.trunk_axis = rest.axis[self.trunk] if self.trunk is not None else np.array([1.0, 0.0, 0.0])
        pan, tilt = robot.role("neck_pan"), robot.role("neck_tilt")
        self.neck = _Axes(robot, ("neck_pan", "neck_tilt")) if pan is not None and tilt is not None else None
        self.toes = [i for i in (robot.role("l_toe"), robot.role("r_toe")) if i is not None]

        self._pack()
        # load (or compile, the first time) the kernel now rather than on the first live frame
        self.solve(np.tile(_T_POSE, (1, 1, 1)))
        z = np.zeros((1, 3))
        z[0, 2] = -1.0
        self.leg_from_plane("l", z, np.array([[0.0, 1.0, 0.0]]), np.ones(1))
        self.ankles_for_up("l", np.zeros((1, 4)), -z)

    def _pack(self) -> None:
        """The rest geometry as flat arrays for the compiled kernel."""
        r = self.robot
        f64 = np.float64
        self._k_arm_idx = np.stack([self.arms[s].idx for s in ("l", "r")]).astype(np.int64)
        self._k_arm_w = np.stack([self.arms[s].w for s in ("l", "r")]).astype(f64)
        self._k_arm_u0 = np.stack([self.arm_u0[s] for s in ("l", "r")]).astype(f64)
        self._k_arm_f0 = np.stack([self.arm_f0[s] for s in ("l", "r")]).astype(f64)
        self._k_arm_lo = np.stack([self.arms[s].lo for s in ("l", "r")]).astype(f64)
        self._k_arm_hi = np.stack([self.arms[s].hi for s in ("l", "r")]).astype(f64)
        self._k_leg_idx = np.stack([self.legs[s].idx for s in ("l", "r")]).astype(np.int64)
        self._k_leg_w = np.stack([self.legs[s].w for s in ("l", "r")]).astype(f64)
        self._k_leg_lo = np.stack([self.legs[s].lo for s in ("l", "r")]).astype(f64)
        self._k_leg_hi = np.stack([self.legs[s].hi for s in ("l", "r")]).astype(f64)
        g = self.leg_geo
        self._k_leg_t0 = np.stack([g[s]["t0"] for s in ("l", "r")]).astype(f64)
        self._k_leg_s0 = np.stack([g[s]["s0"] for s in ("l", "r")]).astype(f64)
        self._k_leg_n0 = np.stack([g[s]["n0"] for s in ("l", "r")]).astype(f64)
        self._k_leg_L = np.array([[g[s]["L1"], g[s]["L2"]] for s in ("l", "r")], dtype=f64)
        #: both legs' rest geometry for compiled code (the balance stage's leg solver)
        self.leg_geometry = kernel.LegGeometry(
            self._k_leg_idx, self._k_leg_w, self._k_leg_lo, self._k_leg_hi, self._k_leg_t0, self._k_leg_s0,
            self._k_leg_n0, self._k_leg_L,
        )  # fmt: skip
        self._k_trunk_idx = -1 if self.trunk is None else int(self.trunk)
        self._k_trunk_w = np.asarray(self.trunk_axis, dtype=f64)
        if self.neck is not None:
            self._k_neck_idx = self.neck.idx.astype(np.int64)
            self._k_neck_w, self._k_neck_lo, self._k_neck_hi = (
                np.asarray(a, f64) for a in (self.neck.w, self.neck.lo, self.neck.hi)
            )
        else:
            self._k_neck_idx = np.array([-1, -1], np.int64)
            self._k_neck_w, self._k_neck_lo, self._k_neck_hi = np.zeros((2, 3)), np.zeros(2), np.zeros(2)
        self._k_standing = np.asarray(r.standing_q, dtype=f64)
        self._k_eyes = np.asarray(self.settings.robot_eyes_cam_m, dtype=f64)
        st = self.settings
        #: the rest geometry and settings as the kernel reads them
        self.params = kernel.RetargetParams(
            self._k_standing, self._k_arm_idx, self._k_arm_w, self._k_arm_u0, self._k_arm_f0, self._k_arm_lo,
            self._k_arm_hi, self._k_leg_idx, self._k_leg_w, self._k_leg_lo, self._k_leg_hi, self._k_leg_t0,
            self._k_leg_s0, self._k_leg_n0, self._k_leg_L, self._k_trunk_idx, self._k_trunk_w, self._k_neck_idx,
            self._k_neck_w, self._k_neck_lo, self._k_neck_hi, self._k_eyes, R_CAM_ROBOT_FACING,
            float(np.deg2rad(st.max_head_lean_deg)), float(np.deg2rad(st.leg_pitch_bias_deg)),
            float(np.deg2rad(st.branch_hysteresis_deg)),
        )  # fmt: skip
        self._params_plain = plain(self.params)

    # ------------------------------------------------------------------------------------------------ public

    def solve(self, p_cam: FloatArray, state: RetargetState | None = None, mode: str | None = None) -> RetargetResult:
        """Joint angles for joint positions ``p_cam`` (T, 20, 3) in the camera frame.

        ``mode`` overrides the settings' mode ("show" or "mirror"). ``state`` carries the arm branches between
        calls (streaming); without it each call starts from the branch nearest the standing pose.
        """
        mode = mode or self.settings.mode
        p_cam = np.ascontiguousarray(p_cam, dtype=np.float64)
        if p_cam.ndim != 3 or p_cam.shape[1:] != (20, 3):
            raise ValueError(f"p_cam must have shape (T, 20, 3), got {p_cam.shape}")
        head_cam = np.ascontiguousarray(p_cam[:, 3])
        P = np.ascontiguousarray(mirror_positions(p_cam)) if mode == "mirror" else p_cam
        T = P.shape[0]
        q = np.empty((T, self.robot.n))
        branch = np.empty((T, 2), np.int8)
        bstate = np.array([(state.branch.get(s, -1) if state is not None else -1) for s in ("l", "r")], np.int64)
        kernel.solve_frames(P, head_cam, self._params_plain, mode == "mirror", bstate, q, branch)
        if state is not None:
            state.branch["l"], state.branch["r"] = int(bstate[0]), int(bstate[1])
        lo, hi = self.robot.lower_rad, self.robot.upper_rad
        return RetargetResult(q=q, branch=branch, limit_excess=np.maximum(lo - q, 0) + np.maximum(q - hi, 0))

    def leg_from_plane(self, s: str, d: FloatArray, n: FloatArray, frac: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Hip (yaw, roll, pitch) (T, 3) and knee (T,) of leg ``s`` for hip→heel directions ``d`` (T, 3), leg-plane
        normals ``n`` (T, 3) and length fractions ``frac`` (T,) — the §4.3 leg-length mechanism."""
        k = 0 if s == "l" else 1
        out = np.empty((d.shape[0], 4))
        kernel.leg_solve_batch(
            self._k_leg_w[k],
            self._k_leg_lo[k],
            self._k_leg_hi[k],
            self._k_leg_t0[k],
            self._k_leg_s0[k],
            self._k_leg_n0[k],
            float(self._k_leg_L[k, 0]),
            float(self._k_leg_L[k, 1]),
            np.ascontiguousarray(d, np.float64),
            np.ascontiguousarray(n, np.float64),
            np.ascontiguousarray(frac, np.float64),
            out,
        )
        return out[:, :3], out[:, 3]

    def ankles_for_up(self, s: str, leg4: FloatArray, up_robot: FloatArray) -> FloatArray:
        """Ankle (pitch, roll) (T, 2) that make the sole's normal point along ``up_robot`` (T, 3), given the
        leg's hip yaw, roll, pitch and knee ``leg4`` (T, 4) — closed form, used by the balance stage (§5.2)."""
        k = 0 if s == "l" else 1
        leg4 = np.ascontiguousarray(leg4, np.float64)
        up = np.ascontiguousarray(np.broadcast_to(up_robot, (leg4.shape[0], 3)), np.float64)
        out = np.empty((leg4.shape[0], 2))
        kernel.ankles_batch(self._k_leg_w[k], self._k_leg_lo[k], self._k_leg_hi[k], leg4, up, out)
        return out
