"""Fidelity of an imitation: per limb segment, the angle between the human segment's direction in the human
hip frame and the robot segment's direction in the robot (pelvis) frame — sides swapped in face-to-face mode,
where the robot is the operator's mirror image.

Segments: upper arms, forearms, thighs, shanks, trunk (the shoulder line, which the trunk roll turns) and head
(shoulder centre → head; robot: neck → top of the head).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from kinemimic.retarget.human import mirror_positions
from kinemimic.robot.model import RobotModel
from kinemimic.skeleton import Joint, hip_frame

FloatArray = NDArray[np.float64]

J = Joint
#: segment name → (human from, human to) joints
HUMAN_SEGMENTS: dict[str, tuple[Joint, Joint]] = {
    "l_upper_arm": (J.SHOULDER_LEFT, J.ELBOW_LEFT),
    "r_upper_arm": (J.SHOULDER_RIGHT, J.ELBOW_RIGHT),
    "l_forearm": (J.ELBOW_LEFT, J.WRIST_LEFT),
    "r_forearm": (J.ELBOW_RIGHT, J.WRIST_RIGHT),
    "l_thigh": (J.HIP_LEFT, J.KNEE_LEFT),
    "r_thigh": (J.HIP_RIGHT, J.KNEE_RIGHT),
    "l_shank": (J.KNEE_LEFT, J.ANKLE_LEFT),
    "r_shank": (J.KNEE_RIGHT, J.ANKLE_RIGHT),
    "trunk": (J.SHOULDER_RIGHT, J.SHOULDER_LEFT),
    "head": (J.SHOULDER_CENTER, J.HEAD),
}
#: segment groups reported
GROUPS: dict[str, tuple[str, ...]] = {
    "upper_arm": ("l_upper_arm", "r_upper_arm"),
    "forearm": ("l_forearm", "r_forearm"),
    "thigh": ("l_thigh", "r_thigh"),
    "shank": ("l_shank", "r_shank"),
    "trunk": ("trunk",),
    "head": ("head",),
}


def _robot_points(robot: RobotModel) -> dict[str, tuple[tuple[str, Any], tuple[str, Any]]]:
    """segment → ((kind, id), (kind, id)) with kind 'joint' (anchor) or 'site'."""

    def jt(role: str) -> tuple[str, Any]:
        i = robot.role(role)
        return ("joint", int(robot.joint_ids[i])) if i is not None else ("none", None)

    def st(key: str) -> tuple[str, Any]:
        return ("site", robot.sites[key]) if key in robot.sites else ("none", None)

    pts = {}
    for s in ("l", "r"):
        pts[f"{s}_upper_arm"] = (jt(f"{s}_shoulder_roll"), jt(f"{s}_elbow"))
        pts[f"{s}_forearm"] = (jt(f"{s}_elbow"), st(f"{s}_hand"))
        pts[f"{s}_thigh"] = (jt(f"{s}_hip_pitch"), jt(f"{s}_knee"))
        pts[f"{s}_shank"] = (jt(f"{s}_knee"), jt(f"{s}_ankle_pitch"))
    pts["trunk"] = (jt("r_shoulder_pitch"), jt("l_shoulder_pitch"))
    pts["head"] = (jt("neck_pan"), st("head_top"))
    return pts


def robot_segments(robot: RobotModel, Q: FloatArray) -> dict[str, FloatArray]:
    """Unit directions (T, 3) of each robot segment in the robot frame, for joint angles ``Q`` (T, n)."""
    pts = _robot_points(robot)
    pts = {k: v for k, v in pts.items() if v[0][0] != "none" and v[1][0] != "none"}
    T = Q.shape[0]
    out = {k: np.empty((T, 3)) for k in pts}
    m, d = robot.model, mujoco.MjData(robot.model)
    base = robot.qpos(robot.standing_q)
    for i in range(T):
        d.qpos[:] = base
        d.qpos[robot.qpos_index] = Q[i]
        mujoco.mj_kinematics(m, d)
        for k, (a, b) in pts.items():
            pa = d.xanchor[a[1]] if a[0] == "joint" else d.site_xpos[a[1]]
            pb = d.xanchor[b[1]] if b[0] == "joint" else d.site_xpos[b[1]]
            out[k][i] = pb - pa
    return {k: v / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-12) for k, v in out.items()}


def human_segments(p_cam: FloatArray, mode: str = "show") -> dict[str, FloatArray]:
    """Unit directions (T, 3) of each human segment in the hip frame (mirror image in face-to-face mode)."""
    p = mirror_positions(p_cam) if mode == "mirror" else np.asarray(p_cam)
    R = hip_frame(p)
    out = {}
    for k, (a, b) in HUMAN_SEGMENTS.items():
        v = np.einsum("tji,tj->ti", R, p[:, b] - p[:, a])
        out[k] = v / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-12)
    return out


@dataclass(frozen=True)
class Fidelity:
    """Per-frame segment errors (deg) and their summary."""

    errors_deg: dict[str, FloatArray]

    def summary(self) -> dict[str, Any]:
        allv = np.concatenate(list(self.errors_deg.values()))
        per = {}
        for g, segs in GROUPS.items():
            vals = [self.errors_deg[s] for s in segs if s in self.errors_deg]
            if vals:
                v = np.concatenate(vals)
                per[g] = {"mean": round(float(v.mean()), 2), "p95": round(float(np.percentile(v, 95)), 2)}
        return {
            "mean": round(float(allv.mean()), 2),
            "p95": round(float(np.percentile(allv, 95)), 2),
            "per_segment": per,
        }


def fidelity(
    robot: RobotModel,
    p_cam: FloatArray,
    Q: FloatArray,
    mode: str = "show",
    mask: NDArray[np.bool_] | None = None,
) -> Fidelity:
    """Fidelity of joint angles ``Q`` (T, n) against skeleton positions ``p_cam`` (T, 20, 3)."""
    if mask is not None:
        p_cam, Q = p_cam[mask], Q[mask]
    h = human_segments(p_cam, mode)
    r = robot_segments(robot, Q)
    err = {}
    for k, v in r.items():
        c = np.clip(np.sum(v * h[k], axis=1), -1.0, 1.0)
        err[k] = np.rad2deg(np.arccos(c))
    return Fidelity(err)
