"""The optimization approach kinemimic is measured against: GMR-style differential IK with mink.

Per frame, as General Motion Retargeting does it: the human keypoints, expressed in the human hip frame and
scaled per limb to the robot (each segment keeps its human direction and takes the robot's length, chained
from the robot's shoulder or hip), become position targets of frame tasks on the robot's elbows, hands, knees
and ankles; a posture task pulls toward the standing pose; configuration and velocity limits bound the step;
the QP is solved by daqp, up to ``max_iterations`` times per frame with an early stop when the task error
stops falling, warm-started from the previous frame's solution.

The robot is the same model (a copy of its MJCF with the profile's limits written in) with a fixed torso: the
free joint removed and the root (pelvis) at the origin, so its frame is the robot frame of
:mod:`kinemimic.bench.metrics`. Needs the ``bench`` extra (``pip install kinemimic[bench]``: mink, daqp).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from kinemimic.errors import MissingExtraError, RobotProfileError
from kinemimic.retarget.human import mirror_positions
from kinemimic.robot.model import RobotModel
from kinemimic.skeleton import Joint

FloatArray = NDArray[np.float64]

J = Joint
#: tracked point → (robot role whose anchor it is, or a profile site key), chain root role, human (from, to)
_POINTS: dict[str, tuple[str, str, Joint, Joint]] = {
    "l_elbow": ("joint:l_elbow", "l_shoulder_roll", J.SHOULDER_LEFT, J.ELBOW_LEFT),
    "l_hand": ("site:l_hand", "l_elbow", J.ELBOW_LEFT, J.WRIST_LEFT),
    "r_elbow": ("joint:r_elbow", "r_shoulder_roll", J.SHOULDER_RIGHT, J.ELBOW_RIGHT),
    "r_hand": ("site:r_hand", "r_elbow", J.ELBOW_RIGHT, J.WRIST_RIGHT),
    "l_knee": ("joint:l_knee", "l_hip_pitch", J.HIP_LEFT, J.KNEE_LEFT),
    "l_ankle": ("joint:l_ankle_pitch", "l_knee", J.KNEE_LEFT, J.ANKLE_LEFT),
    "r_knee": ("joint:r_knee", "r_hip_pitch", J.HIP_RIGHT, J.KNEE_RIGHT),
    "r_ankle": ("joint:r_ankle_pitch", "r_knee", J.KNEE_RIGHT, J.ANKLE_RIGHT),
}
#: the chains: each point's target is its parent's target (or the robot's limb root) plus the scaled segment
_PARENT: dict[str, str | None] = {
    "l_elbow": None,
    "l_hand": "l_elbow",
    "r_elbow": None,
    "r_hand": "r_elbow",
    "l_knee": None,
    "l_ankle": "l_knee",
    "r_knee": None,
    "r_ankle": "r_knee",
}


@dataclass(frozen=True)
class BaselineSettings:
    """Weights and solver settings of the differential IK.

    ``*_cost``: position cost of each frame task (1/m); ``posture_cost`` of the posture task (1/rad);
    ``damping``: Levenberg–Marquardt damping of the QP; ``dt_s``: the integration step of one iteration (the
    frame period; the velocity limit bounds each iteration's step to ``max_velocity * dt_s``);
    ``tolerance_m``: stop iterating when the summed position error falls by less than this.

    The defaults are the best for fidelity of sweeps on two MSRC-12 recordings (the last one is
    ``benchmarks/baseline_mink.py``: hand cost 0.2–1, ankle cost 0.3–1, posture 1e-3–1e-2, damping 1e-4 and
    1e-2; earlier ones spanned hand 0.1–3, posture 1e-4–1e-1, damping 1e-5–1e-1); the same setting won on
    both the M-bot and the OP3. A hand cost below the elbow's lets the upper arm follow the human's
    instead of being pulled off it to bring the hand closer.
    """

    elbow_cost: float = 1.0
    hand_cost: float = 0.3
    knee_cost: float = 1.0
    ankle_cost: float = 1.0
    posture_cost: float = 1e-3
    damping: float = 1e-4
    max_iterations: int = 10
    tolerance_m: float = 1e-3
    dt_s: float = 1.0 / 30.0
    solver: str = "daqp"
    velocity_limit: bool = True


def require_mink() -> Any:
    try:
        import daqp  # noqa: F401
        import mink
    except ImportError as exc:
        raise MissingExtraError(str(exc.name or "mink"), "bench") from None
    return mink


def fixed_base_model(robot: RobotModel, extra_sites: dict[str, tuple[str, FloatArray]] | None = None) -> mujoco.MjModel:
    """A copy of ``robot``'s MJCF with the root's free joint removed, the root at the origin, the profile's
    limits written in, and ``extra_sites`` (name → (body name, position (3,) m in that body)) added."""
    spec = mujoco.MjSpec.from_file(str(robot.mjcf_path)) if not robot.added_sites else robot.spec()
    root_name = mujoco.mj_id2name(robot.model, mujoco.mjtObj.mjOBJ_BODY, robot.root_body)
    for j in list(spec.joints):
        if j.type == mujoco.mjtJoint.mjJNT_FREE:
            spec.delete(j)
    root = spec.body(root_name)
    root.pos = [0.0, 0.0, 0.0]
    root.quat = [1.0, 0.0, 0.0, 0.0]
    for name, lo, hi in zip(robot.joint_names, robot.lower_rad, robot.upper_rad, strict=True):
        j = spec.joint(name)
        j.range = [float(lo), float(hi)]
        j.limited = mujoco.mjtLimited.mjLIMITED_TRUE
    for name, (body, pos) in (extra_sites or {}).items():
        spec.body(body).add_site(name=name, pos=[float(v) for v in pos])
    return spec.compile()


class MinkBaseline:
    """GMR-style retargeting of one skeleton stream onto ``robot``. ``step`` one frame, ``run`` a sequence."""

    def __init__(self, robot: RobotModel, settings: BaselineSettings | None = None) -> None:
        mink = require_mink()
        self._mink = mink
        self.robot = robot
        self.settings = s = settings or BaselineSettings()
        m0 = robot.model
        extra: dict[str, tuple[str, FloatArray]] = {}
        self._site_of: dict[str, str] = {}
        for key, (what, _root, _a, _b) in _POINTS.items():
            kind, name = what.split(":")
            if kind == "site":
                sid = robot.sites[name]
                self._site_of[key] = mujoco.mj_id2name(m0, mujoco.mjtObj.mjOBJ_SITE, sid)
            else:
                jid = int(robot.joint_ids[robot.roles[name]])
                body = mujoco.mj_id2name(m0, mujoco.mjtObj.mjOBJ_BODY, int(m0.jnt_bodyid[jid]))
                site = f"kinemimic_baseline_{key}"
                extra[site] = (body, np.array(m0.jnt_pos[jid]))
                self._site_of[key] = site
        for role in ("l_shoulder_roll", "r_shoulder_roll", "l_hip_pitch", "r_hip_pitch"):
            jid = int(robot.joint_ids[robot.roles[role]])
            body = mujoco.mj_id2name(m0, mujoco.mjtObj.mjOBJ_BODY, int(m0.jnt_bodyid[jid]))
            extra[f"kinemimic_baseline_{role}"] = (body, np.array(m0.jnt_pos[jid]))
        self.model = m = fixed_base_model(robot, extra)
        self._qadr = np.array(
            [m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)] for n in robot.joint_names],
            dtype=np.int64,
        )
        if m.nq != robot.n or len(set(self._qadr.tolist())) != robot.n:
            raise RobotProfileError(f"{robot.name}: the baseline needs every hinge of the model in the profile")
        self._sid = {k: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, v) for k, v in self._site_of.items()}
        self._root_sid = {
            r: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"kinemimic_baseline_{r}")
            for r in ("l_shoulder_roll", "r_shoulder_roll", "l_hip_pitch", "r_hip_pitch")
        }
        # robot segment lengths at rest (they do not change with q)
        d0 = mujoco.MjData(m)
        mujoco.mj_kinematics(m, d0)
        self.length_m: dict[str, float] = {}
        for key, (_what, root, _a, _b) in _POINTS.items():
            parent = _PARENT[key]
            p0 = d0.site_xpos[self._sid[parent]] if parent else d0.site_xpos[self._root_sid[root]]
            self.length_m[key] = float(np.linalg.norm(d0.site_xpos[self._sid[key]] - p0))
        cost = {"elbow": s.elbow_cost, "hand": s.hand_cost, "knee": s.knee_cost, "ankle": s.ankle_cost}
        self.tasks = {
            k: mink.FrameTask(self._site_of[k], "site", position_cost=cost[k.split("_")[1]], orientation_cost=0.0)
            for k in _POINTS
        }
        self.posture = mink.PostureTask(m, cost=s.posture_cost)
        self.limits = [mink.ConfigurationLimit(m)]
        if s.velocity_limit:
            self.limits.append(
                mink.VelocityLimit(m, dict(zip(robot.joint_names, robot.max_velocity_rad_s, strict=True)))
            )
        self._q_stand = np.zeros(m.nq)
        self._q_stand[self._qadr] = robot.standing_q
        self.iterations: list[int] = []
        self.reset()

    def reset(self) -> None:
        """Start again from the standing pose (no warm start)."""
        self.configuration = self._mink.Configuration(self.model, self._q_stand.copy())
        self.posture.set_target(self._q_stand)

    # ------------------------------------------------------------------------------------------ targets

    def targets(self, p_cam: FloatArray) -> dict[str, FloatArray]:
        """Position targets (3,) m in the robot frame for one skeleton ``p_cam`` (20, 3): each human segment's
        direction in the hip frame at the robot's segment length, chained from the robot's current shoulder
        (roll anchor) or hip (pitch anchor)."""
        p = np.asarray(p_cam, dtype=np.float64)
        z = p[J.SHOULDER_CENTER] - p[J.HIP_CENTER]
        z /= np.linalg.norm(z)
        y = p[J.HIP_LEFT] - p[J.HIP_RIGHT]
        y -= (y @ z) * z
        y /= np.linalg.norm(y)
        R = np.stack([np.cross(y, z), y, z], axis=1)  # columns: hip frame axes in the camera frame
        a = np.array([v[2] for v in _POINTS.values()])
        b = np.array([v[3] for v in _POINTS.values()])
        seg = (p[b] - p[a]) @ R
        seg /= np.maximum(np.linalg.norm(seg, axis=1, keepdims=True), 1e-12)
        xpos = self.configuration.data.site_xpos
        out: dict[str, FloatArray] = {}
        for i, (key, (_what, root, _a, _b)) in enumerate(_POINTS.items()):
            parent = _PARENT[key]
            start = out[parent] if parent else xpos[self._root_sid[root]]
            out[key] = start + self.length_m[key] * seg[i]
        return out

    def _error_m(self, targets: dict[str, FloatArray]) -> float:
        xpos = self.configuration.data.site_xpos
        return float(sum(np.linalg.norm(xpos[self._sid[k]] - t) for k, t in targets.items()))

    # ------------------------------------------------------------------------------------------ solving

    def step(self, p_cam: FloatArray, mode: str = "show") -> FloatArray:
        """Joint angles (n,) rad in the profile's order for one skeleton ``p_cam`` (20, 3) in the camera
        frame; the solution stays as the next frame's warm start."""
        mink, s = self._mink, self.settings
        if mode == "mirror":
            p_cam = mirror_positions(np.asarray(p_cam))
        targets = self.targets(p_cam)
        for k, t in targets.items():
            self.tasks[k].set_target(mink.SE3.from_translation(t))
        tasks = [*self.tasks.values(), self.posture]
        cfg = self.configuration
        err = self._error_m(targets)
        it = 0
        while it < s.max_iterations:
            v = mink.solve_ik(cfg, tasks, s.dt_s, s.solver, damping=s.damping, limits=self.limits)
            cfg.integrate_inplace(v, s.dt_s)
            it += 1
            new = self._error_m(targets)
            if err - new < s.tolerance_m:
                break
            err = new
        self.iterations.append(it)
        return cfg.q[self._qadr].copy()

    def run(self, P_cam: FloatArray, mode: str = "show") -> tuple[FloatArray, FloatArray]:
        """Joint angles (T, n) for skeletons ``P_cam`` (T, 20, 3), from a fresh start, and the wall time
        (T,) s of each frame."""
        self.reset()
        P = np.asarray(P_cam, dtype=np.float64)
        Q = np.empty((P.shape[0], self.robot.n))
        dt = np.empty(P.shape[0])
        for i in range(P.shape[0]):
            t0 = time.perf_counter()
            Q[i] = self.step(P[i], mode)
            dt[i] = time.perf_counter() - t0
        return Q, dt
