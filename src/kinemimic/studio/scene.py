"""The studio's 3D view: the robot built from its own MJCF geoms, posed by MuJoCo forward kinematics, the
operator's skeleton beside it, the COM and the support polygon on the floor.

:class:`RobotView` adds its nodes to a viser scene once and :meth:`RobotView.show` sends only poses: the
primitive geoms as instances of three batched unit meshes, the mesh geoms by their body's frame.
World frame: z up, the robot standing on the floor (its lowest sole at z = 0) at the origin, facing +x.
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from kinemimic.robot import RobotModel
from kinemimic.skeleton import BONES, N_JOINTS, NOT_TRACKED

FloatArray = NDArray[np.float64]

#: Where the operator's skeleton stands beside the robot (m, world frame).
SKELETON_OFFSET_M = (0.0, 0.45, 0.0)
#: Kinect camera frame (x to the sensor's left, y up, z into the scene) to the world (z up), the person facing
#: the sensor shown facing +x like the robot: x_w = -z_c, y_w = -x_c, z_w = y_c.
CAM_TO_WORLD = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def geom_mesh(model: mujoco.MjModel, g: int) -> tuple[FloatArray, NDArray[np.int64]] | None:
    """Vertices (V, 3) m in the geom's frame and faces (F, 3) of geom ``g``, or None for a plane or height
    field (the floor is drawn as a grid)."""
    import trimesh

    kind = int(model.geom_type[g])
    size = np.asarray(model.geom_size[g], dtype=np.float64)
    T = mujoco.mjtGeom
    if kind == T.mjGEOM_BOX:
        m = trimesh.creation.box(extents=2.0 * size)
    elif kind == T.mjGEOM_SPHERE:
        m = trimesh.creation.icosphere(subdivisions=2, radius=size[0])
    elif kind == T.mjGEOM_ELLIPSOID:
        m = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
        m.vertices = m.vertices * size[None, :3]
    elif kind == T.mjGEOM_CAPSULE:
        m = trimesh.creation.capsule(height=2.0 * size[1], radius=size[0], count=[12, 12])
    elif kind == T.mjGEOM_CYLINDER:
        m = trimesh.creation.cylinder(radius=size[0], height=2.0 * size[1], sections=16)
    elif kind == T.mjGEOM_MESH:
        mid = int(model.geom_dataid[g])
        v0, nv = int(model.mesh_vertadr[mid]), int(model.mesh_vertnum[mid])
        f0, nf = int(model.mesh_faceadr[mid]), int(model.mesh_facenum[mid])
        return np.array(model.mesh_vert[v0 : v0 + nv], np.float64), np.array(model.mesh_face[f0 : f0 + nf], np.int64)
    else:
        return None
    return np.asarray(m.vertices, np.float64), np.asarray(m.faces, np.int64)


def geom_rgb(model: mujoco.MjModel, g: int) -> tuple[int, int, int]:
    """The geom's colour (its material's where it has one), 0-255."""
    mat = int(model.geom_matid[g])
    rgba = model.mat_rgba[mat] if mat >= 0 else model.geom_rgba[g]
    return tuple(int(round(255 * float(c))) for c in rgba[:3])  # type: ignore[return-value]


def skeleton_world(positions: FloatArray, height_m: float) -> FloatArray:
    """Kinect joint positions (20, 3) camera frame -> world (20, 3), scaled so the person is ``height_m``
    tall, feet on the floor, hips above :data:`SKELETON_OFFSET_M`."""
    p = np.asarray(positions, np.float64) @ CAM_TO_WORLD.T
    span = float(p[:, 2].max() - p[:, 2].min())
    s = height_m / span if span > 1e-6 else 1.0
    p = (p - p[0]) * s
    p[:, 2] -= p[:, 2].min()
    return p + np.asarray(SKELETON_OFFSET_M)


def convex_hull_2d(points: FloatArray) -> FloatArray:
    """Counter-clockwise convex hull (H, 2) of ``points`` (N, 2) (monotone chain)."""
    pts = sorted(map(tuple, np.asarray(points, np.float64)[:, :2]))
    if len(pts) <= 2:
        return np.array(pts)

    def cross(o: Any, a: Any, b: Any) -> float:
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list[Any] = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    upper: list[Any] = []
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1])


def hull_margin(point: FloatArray, hull: FloatArray) -> float:
    """Signed distance (m) of ``point`` (2,) inside the convex polygon ``hull`` (H, 2, counter-clockwise):
    positive inside (distance to the nearest edge), negative outside."""
    p = np.asarray(point, np.float64)[:2]
    a = hull
    b = np.roll(hull, -1, axis=0)
    e = b - a
    length = np.linalg.norm(e, axis=1)
    ok = length > 1e-12
    n = np.stack([-e[:, 1], e[:, 0]], axis=1)[ok] / length[ok, None]  # inward normals (CCW)
    d = ((p - a[ok]) * n).sum(axis=1)
    return float(d.min()) if len(d) else 0.0


class RobotPose:
    """Forward kinematics of ``robot`` for display: :meth:`at` gives every body's position (nbody, 3) and
    quaternion (nbody, 4, wxyz) with the lowest sole on the floor, and the soles' corners, the COM."""

    def __init__(self, robot: RobotModel) -> None:
        self.robot = robot
        self.model = robot.model
        self.data = mujoco.MjData(robot.model)
        self._soles = [robot.sites["l_sole"], robot.sites["r_sole"]]
        hl, hw = robot.sole_half_length_m, robot.sole_half_width_m
        self._corners = np.array([[hl, hw, 0.0], [hl, -hw, 0.0], [-hl, -hw, 0.0], [-hl, hw, 0.0]])

    def at(self, q: FloatArray) -> dict[str, FloatArray]:
        d = self.data
        m = self.model
        d.qpos[:] = self.robot.qpos(np.asarray(q, np.float64))
        mujoco.mj_kinematics(m, d)
        lift = -float(d.site_xpos[self._soles, 2].min())
        xpos = d.xpos.copy()
        xpos[:, 2] += lift
        corners = []
        for s in self._soles:
            R = d.site_xmat[s].reshape(3, 3)
            c = d.site_xpos[s] + self._corners @ R.T
            c[:, 2] += lift
            corners.append(c)
        mass = self.robot.body_mass
        com = (mass[:, None] * d.xipos).sum(axis=0) / mass.sum()
        com[2] += lift
        return {"xpos": xpos, "xquat": d.xquat.copy(), "soles": np.array(corners), "com": com, "lift": lift}

    def support_margin(self, pose: dict[str, FloatArray], support: str = "double") -> tuple[float, FloatArray]:
        """The COM's signed distance (m) inside the support polygon and the polygon (H, 2): both soles'
        corners in double support, the support foot's ("left"/"right") on one."""
        soles = pose["soles"]
        if support == "left":
            pts = soles[0]
        elif support == "right":
            pts = soles[1]
        else:
            pts = soles.reshape(-1, 3)
        hull = convex_hull_2d(pts[:, :2])
        return hull_margin(pose["com"][:2], hull), hull


def mat_to_wxyz(R: FloatArray) -> FloatArray:
    """Rotation matrices (N, 3, 3) to unit quaternions (N, 4) w, x, y, z."""
    R = np.asarray(R, np.float64).reshape(-1, 3, 3)
    out = np.empty((len(R), 4))
    for k in range(len(R)):
        mujoco.mju_mat2Quat(out[k], R[k].reshape(9))
    return out


#: The unit primitives the geoms are instances of: a box of half-size 1, a sphere and a cylinder of radius 1
#: (the cylinder 2 long along z). A capsule is a cylinder and two spheres.
PRIMITIVES = ("box", "sphere", "cylinder")


def _unit(kind: str) -> tuple[FloatArray, NDArray[np.int64]]:
    import trimesh

    if kind == "box":
        m = trimesh.creation.box(extents=(2.0, 2.0, 2.0))
    elif kind == "sphere":
        m = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
    else:
        m = trimesh.creation.cylinder(radius=1.0, height=2.0, sections=20)
    return np.asarray(m.vertices, np.float64), np.asarray(m.faces, np.int64)


class RobotView:
    """The robot, the skeleton, COM and support polygon as nodes of the viser ``scene`` under ``root``.

    Boxes, spheres, ellipsoids, cylinders and capsules are instances of three unit primitives (one batched
    mesh each, so a pose update is a few messages whatever the robot); mesh geoms are meshes under their
    body's frame."""

    def __init__(self, scene: Any, robot: RobotModel, root: str = "/robot") -> None:
        self.scene = scene
        self.robot = robot
        self.root = root
        self.pose = RobotPose(robot)
        m = robot.model
        T = mujoco.mjtGeom
        # per primitive: (geom, offset along the geom's z in units of size[1] (capsule caps), scale (3,), rgb)
        inst: dict[str, list[tuple[int, float, tuple[float, float, float], tuple[int, int, int]]]] = {
            k: [] for k in PRIMITIVES
        }
        self.bodies: dict[int, Any] = {}
        self.geom_count = 0
        for g in range(m.ngeom):
            kind, size, rgb = int(m.geom_type[g]), np.asarray(m.geom_size[g]), geom_rgb(m, g)
            if m.geom_rgba[g][3] == 0.0 or kind in (T.mjGEOM_PLANE, T.mjGEOM_HFIELD):
                continue
            self.geom_count += 1
            if kind == T.mjGEOM_BOX:
                inst["box"].append((g, 0.0, tuple(size), rgb))
            elif kind == T.mjGEOM_SPHERE:
                inst["sphere"].append((g, 0.0, (size[0],) * 3, rgb))
            elif kind == T.mjGEOM_ELLIPSOID:
                inst["sphere"].append((g, 0.0, tuple(size), rgb))
            elif kind == T.mjGEOM_CYLINDER:
                inst["cylinder"].append((g, 0.0, (size[0], size[0], size[1]), rgb))
            elif kind == T.mjGEOM_CAPSULE:
                inst["cylinder"].append((g, 0.0, (size[0], size[0], size[1]), rgb))
                inst["sphere"].append((g, 1.0, (size[0],) * 3, rgb))
                inst["sphere"].append((g, -1.0, (size[0],) * 3, rgb))
            else:  # a mesh: under its body's frame
                mesh = geom_mesh(m, g)
                if mesh is None:
                    continue
                b = int(m.geom_bodyid[g])
                if b not in self.bodies:
                    self.bodies[b] = scene.add_frame(f"{root}/body{b}", show_axes=False)
                scene.add_mesh_simple(
                    f"{root}/body{b}/geom{g}", vertices=mesh[0], faces=mesh[1], color=rgb,
                    position=tuple(m.geom_pos[g]), wxyz=tuple(m.geom_quat[g]),
                )  # fmt: skip
        self._inst: dict[str, tuple[NDArray[np.int64], FloatArray, FloatArray]] = {}
        self.batches: dict[str, Any] = {}
        for kind, rows in inst.items():
            if not rows:
                continue
            geoms = np.array([r[0] for r in rows], np.int64)
            offset = np.array([r[1] for r in rows]) * m.geom_size[geoms, 1]
            self._inst[kind] = (geoms, offset, np.array([r[2] for r in rows]))
            v, f = _unit(kind)
            n = len(rows)
            self.batches[kind] = scene.add_batched_meshes_simple(
                f"{root}/{kind}s", vertices=v, faces=f, batched_wxyzs=np.tile([1.0, 0, 0, 0], (n, 1)),
                batched_positions=np.zeros((n, 3)), batched_scales=np.array([r[2] for r in rows]),
                batched_colors=np.array([r[3] for r in rows], np.uint8), lod="off",
            )  # fmt: skip
        self._bones = np.array([(int(a), int(c)) for a, c in BONES])
        self.skeleton = scene.add_line_segments(
            "/skeleton", points=np.zeros((len(self._bones), 2, 3)), colors=(40, 110, 220), thickness=0.006
        )
        self.skeleton.visible = False
        self.com_marker = scene.add_icosphere("/com", radius=0.012, color=(230, 60, 40))
        self.com_ground = scene.add_icosphere("/com_floor", radius=0.008, color=(230, 60, 40))
        self.support = scene.add_line_segments(
            "/support", points=np.zeros((4, 2, 3)), colors=(40, 170, 80), thickness=0.004
        )
        self.last_q: FloatArray | None = None
        self.updates = 0

    def remove(self) -> None:
        """Take every node of this view out of the scene."""
        for h in (*self.batches.values(), *self.bodies.values(), self.skeleton, self.com_marker, self.com_ground,
                  self.support):  # fmt: skip
            h.remove()

    def set_robot_visible(self, visible: bool) -> None:
        for h in (*self.bodies.values(), *self.batches.values()):
            h.visible = visible

    def show(self, q: FloatArray, support: str = "double", server: Any = None) -> float:
        """Pose the robot at ``q`` (n,) rad; the COM and support polygon follow. Returns the COM margin (m).
        ``server``: the viser server, to send the whole update as one batch."""
        pose = self.pose.at(q)
        margin, hull = self.pose.support_margin(pose, support)
        d = self.pose.data
        lift = pose["lift"]
        ctx = server.atomic() if server is not None else _Null()
        with ctx:
            for kind, (geoms, offset, _scale) in self._inst.items():
                R = d.geom_xmat[geoms].reshape(-1, 3, 3)
                pos = d.geom_xpos[geoms] + R[:, :, 2] * offset[:, None]
                pos[:, 2] += lift
                h = self.batches[kind]
                h.batched_positions = pos
                h.batched_wxyzs = mat_to_wxyz(R)
            for b, h in self.bodies.items():
                h.position = pose["xpos"][b]
                h.wxyz = pose["xquat"][b]
            com = pose["com"]
            self.com_marker.position = com
            self.com_ground.position = (com[0], com[1], 0.001)
            ring = np.concatenate([hull, hull[:1]])
            seg = np.stack([ring[:-1], ring[1:]], axis=1)
            seg3 = np.concatenate([seg, np.full(seg.shape[:2] + (1,), 0.001)], axis=2)
            self.support.points = seg3
        self.last_q = np.asarray(q, np.float64).copy()
        self.updates += 1
        return margin

    def show_skeleton(self, positions: FloatArray | None, state: NDArray[np.int8] | None = None) -> None:
        """Draw the skeleton (20, 3) camera frame beside the robot, or hide it (None)."""
        if positions is None:
            if self.skeleton.visible:
                self.skeleton.visible = False
            return
        p = skeleton_world(positions, max(self.robot.height_m, 0.2) * 1.1)
        bones = self._bones
        if state is not None and len(state) == N_JOINTS:
            bones = bones[(state[bones[:, 0]] > NOT_TRACKED) & (state[bones[:, 1]] > NOT_TRACKED)]
        self.skeleton.points = p[bones] if len(bones) else np.zeros((1, 2, 3))
        if not self.skeleton.visible:
            self.skeleton.visible = True


class _Null:
    def __enter__(self) -> None:
        return None

    def __exit__(self, *exc: object) -> None:
        return None
