"""A URDF of the robot from its MuJoCo model, for ``/robot_description`` (RViz2's RobotModel, Foxglove's 3D).

Links are the MJCF's bodies (the frames of :mod:`kinemimic.ros2.tf`), with the geoms as visuals (boxes,
spheres and cylinders; a capsule as a cylinder with two spheres); each hinge is a ``revolute`` joint of the
same name, axis and profile limits, so ``/joint_states`` and ``robot_state_publisher`` agree with ``/tf``;
the profile's sites are links on ``fixed`` joints. Hinges are assumed to pivot at their body's origin (as in
the shipped models).
"""

from __future__ import annotations

from xml.sax.saxutils import quoteattr

import mujoco
import numpy as np

from kinemimic.robot.model import RobotModel
from kinemimic.ros2.tf import RobotFrames


def _rpy(quat: np.ndarray) -> tuple[float, float, float]:
    """URDF roll, pitch, yaw (R = Rz(yaw) Ry(pitch) Rx(roll)) of a w x y z quaternion."""
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, np.asarray(quat, np.float64))
    R = R.reshape(3, 3)
    pitch = float(np.arcsin(np.clip(-R[2, 0], -1.0, 1.0)))
    roll = float(np.arctan2(R[2, 1], R[2, 2]))
    yaw = float(np.arctan2(R[1, 0], R[0, 0]))
    return roll, pitch, yaw


def _origin(pos: np.ndarray, quat: np.ndarray) -> str:
    r, p, y = _rpy(quat)
    return f'<origin xyz="{pos[0]:.6g} {pos[1]:.6g} {pos[2]:.6g}" rpy="{r:.6g} {p:.6g} {y:.6g}"/>'


def robot_urdf(robot: RobotModel, frames: RobotFrames | None = None) -> str:
    """The URDF text of ``robot`` (see the module docstring)."""
    frames = frames or RobotFrames(robot)
    m = robot.model
    name_of = {int(b): child for b, (child, _) in zip(frames.body_ids, frames.frames, strict=True)}
    limits = {j.name: (j.lower_rad, j.upper_rad, j.max_velocity_rad_s) for j in robot.joints}
    out = [f"<robot name={quoteattr(robot.name)}>"]
    for b in frames.body_ids:
        b = int(b)
        out.append(f"  <link name={quoteattr(name_of[b])}>")
        for g in range(m.ngeom):
            if int(m.geom_bodyid[g]) != b:
                continue
            gt, size = int(m.geom_type[g]), m.geom_size[g]
            shapes: list[tuple[str, np.ndarray]] = []
            if gt == mujoco.mjtGeom.mjGEOM_BOX:
                shapes.append((f'<box size="{2 * size[0]:.6g} {2 * size[1]:.6g} {2 * size[2]:.6g}"/>', np.zeros(3)))
            elif gt == mujoco.mjtGeom.mjGEOM_SPHERE:
                shapes.append((f'<sphere radius="{size[0]:.6g}"/>', np.zeros(3)))
            elif gt in (mujoco.mjtGeom.mjGEOM_CYLINDER, mujoco.mjtGeom.mjGEOM_CAPSULE):
                shapes.append((f'<cylinder radius="{size[0]:.6g}" length="{2 * size[1]:.6g}"/>', np.zeros(3)))
                if gt == mujoco.mjtGeom.mjGEOM_CAPSULE:
                    for s in (-1.0, 1.0):
                        shapes.append((f'<sphere radius="{size[0]:.6g}"/>', np.array([0.0, 0.0, s * size[1]])))
            rgba = m.geom_rgba[g]
            R = np.empty(9)
            mujoco.mju_quat2Mat(R, m.geom_quat[g])
            for shape, offset in shapes:
                pos = m.geom_pos[g] + R.reshape(3, 3) @ offset
                out.append(
                    f"    <visual>{_origin(pos, m.geom_quat[g])}<geometry>{shape}</geometry>"
                    f'<material name=""><color rgba="{rgba[0]:.3g} {rgba[1]:.3g} {rgba[2]:.3g} {rgba[3]:.3g}"/>'
                    "</material></visual>"
                )
        out.append("  </link>")
    for b, p in zip(frames.body_ids, frames.parent_ids, strict=True):
        b, p = int(b), int(p)
        if p == 0:
            continue
        hinges = [j for j in range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b])
                  if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE] if m.body_jntnum[b] > 0 else []  # fmt: skip
        origin = _origin(m.body_pos[b], m.body_quat[b])
        parent, child = quoteattr(name_of[p]), quoteattr(name_of[b])
        if len(hinges) == 1:
            j = hinges[0]
            jname = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) or f"joint_{j}"
            lo, hi, v = limits.get(jname, (float(m.jnt_range[j, 0]), float(m.jnt_range[j, 1]), 10.0))
            ax = m.jnt_axis[j]
            out.append(
                f'  <joint name={quoteattr(jname)} type="revolute">{origin}<parent link={parent}/>'
                f'<child link={child}/><axis xyz="{ax[0]:.6g} {ax[1]:.6g} {ax[2]:.6g}"/>'
                f'<limit lower="{lo:.6g}" upper="{hi:.6g}" effort="10" velocity="{v:.6g}"/></joint>'
            )
        else:
            out.append(
                f'  <joint name={quoteattr(name_of[b] + "_fixed")} type="fixed">{origin}<parent link={parent}/>'
                f"<child link={child}/></joint>"
            )
    for name, parent, pos, quat in frames.sites:
        out.append(f"  <link name={quoteattr(name)}/>")
        out.append(
            f'  <joint name={quoteattr(name + "_site")} type="fixed">{_origin(pos, quat)}'
            f"<parent link={quoteattr(parent)}/><child link={quoteattr(name)}/></joint>"
        )
    out.append("</robot>")
    return "\n".join(out) + "\n"
