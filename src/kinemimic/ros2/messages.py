"""kinemimic's state as ROS 2 messages (CDR bytes through the ``rosbags`` ROS 2 Humble type store).

======================================= ======================================= ===============================
topic                                   type                                    what
======================================= ======================================= ===============================
``/joint_states``                       ``sensor_msgs/msg/JointState``          the profile's joints: position
                                                                                rad, velocity rad/s
``/tf``                                 ``tf2_msgs/msg/TFMessage``              every body in its parent
                                                                                (:mod:`kinemimic.ros2.tf`)
``/tf_static``                          ``tf2_msgs/msg/TFMessage``              the sites on their bodies; the
                                                                                skeleton's ``camera`` frame
``/robot_description``                  ``std_msgs/msg/String``                 the URDF (:mod:`.urdf`)
``/kinemimic/skeleton``                 ``visualization_msgs/msg/MarkerArray``  the operator's joints and bones
``/kinemimic/balance/com``              ``geometry_msgs/msg/PointStamped``      COM, m, floor frame
``/kinemimic/balance/margin``           ``std_msgs/msg/Float64``                COM to support edge, m (+ in)
``/kinemimic/balance/support``          ``std_msgs/msg/UInt8``                  0 double, 1 left, 2 right
``/kinemimic/balance/stability``        ``std_msgs/msg/UInt8``                  0 stable, 1 limit, 2 corrected
``/kinemimic/balance/support_polygon``  ``geometry_msgs/msg/PolygonStamped``    hull of the soles down, floor
======================================= ======================================= ===============================

``/tf_static`` and ``/robot_description`` are latched (transient local), as ``robot_state_publisher`` and
``static_transform_publisher`` offer them. The skeleton's points are the sensor's data as recorded, in the
``camera`` frame (Kinect camera space: x to the sensor's left, y up, z away from it); ``/tf_static`` places
that frame so the operator stands on the floor beside the robot (:data:`OPERATOR_OFFSET_Y_M` to its left),
facing the robot's forward.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from kinemimic.errors import MissingExtraError
from kinemimic.robot.model import RobotModel
from kinemimic.ros2.tf import FLOOR_FRAME, RobotFrames
from kinemimic.skeleton import BONES, INFERRED, TRACKED, Joint

FloatArray = NDArray[np.float64]

CAMERA_FRAME = "camera"
OPERATOR_OFFSET_Y_M = 0.8
#: Columns: the camera's axes in the floor frame (camera x -> floor -y, y -> z, z -> -x).
R_FLOOR_CAMERA = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])

JOINT_STATES = "/joint_states"
TF = "/tf"
TF_STATIC = "/tf_static"
ROBOT_DESCRIPTION = "/robot_description"
SKELETON = "/kinemimic/skeleton"
COM = "/kinemimic/balance/com"
MARGIN = "/kinemimic/balance/margin"
SUPPORT = "/kinemimic/balance/support"
STABILITY = "/kinemimic/balance/stability"
POLYGON = "/kinemimic/balance/support_polygon"

#: topic -> (message type, latched)
TOPICS: dict[str, tuple[str, bool]] = {
    JOINT_STATES: ("sensor_msgs/msg/JointState", False),
    TF: ("tf2_msgs/msg/TFMessage", False),
    TF_STATIC: ("tf2_msgs/msg/TFMessage", True),
    ROBOT_DESCRIPTION: ("std_msgs/msg/String", True),
    SKELETON: ("visualization_msgs/msg/MarkerArray", False),
    COM: ("geometry_msgs/msg/PointStamped", False),
    MARGIN: ("std_msgs/msg/Float64", False),
    SUPPORT: ("std_msgs/msg/UInt8", False),
    STABILITY: ("std_msgs/msg/UInt8", False),
    POLYGON: ("geometry_msgs/msg/PolygonStamped", False),
}


def _cdr_string(text: str) -> bytes:
    """A CDR string without its alignment: uint32 length (with the NUL), the UTF-8 bytes, NUL."""
    b = text.encode() + b"\0"
    return struct.pack("<I", len(b)) + b


class TFWriter:
    """``tf2_msgs/msg/TFMessage`` to CDR (little endian) for fixed (parent, child) frame pairs, written
    directly: the type store's generic serialiser builds an object per transform, this packs numbers."""

    def __init__(self, pairs: Sequence[tuple[str, str]]) -> None:
        self.pairs = [(_cdr_string(parent), _cdr_string(child)) for parent, child in pairs]

    def write(self, t_ns: int, translation: FloatArray, rotation_wxyz: FloatArray) -> bytes:
        """``translation`` (k, 3) m and ``rotation_wxyz`` (k, 4) of the pairs, all stamped ``t_ns``."""
        out = bytearray(b"\x00\x01\x00\x00")  # CDR little endian; offsets below count from after it
        out += struct.pack("<I", len(self.pairs))
        stamp = struct.pack("<iI", int(t_ns // 1_000_000_000), int(t_ns % 1_000_000_000))
        xyzw = np.asarray(rotation_wxyz, np.float64)[:, [1, 2, 3, 0]]
        tr = np.asarray(translation, np.float64)
        for k, (parent, child) in enumerate(self.pairs):
            out += b"\0" * (-(len(out) - 4) % 4)
            out += stamp
            out += parent
            out += b"\0" * (-(len(out) - 4) % 4)
            out += child
            out += b"\0" * (-(len(out) - 4) % 8)
            out += tr[k].tobytes() + xyzw[k].tobytes()
        return bytes(out)


def typestore() -> Any:
    """The ROS 2 Humble type store of ``rosbags`` (the ``ros`` extra)."""
    try:
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise MissingExtraError("rosbags", "ros") from None
    return get_typestore(Stores.ROS2_HUMBLE)


def camera_placement(positions: FloatArray, state: NDArray[np.int8]) -> FloatArray:
    """Where the ``camera`` frame's origin sits in the floor frame (3,) m, for skeletons ``positions``
    (T, 20, 3) with ``state`` (T, 20): the operator's median hip centre beside the robot, the lower foot on the
    floor (the median over the tracked frames of the lowest foot or ankle)."""
    P = np.asarray(positions, np.float64).reshape(-1, 20, 3)
    ok = np.asarray(state).reshape(-1, 20)[:, int(Joint.HIP_CENTER)] > 0
    if not ok.any():
        return np.array([0.0, OPERATOR_OFFSET_Y_M, 0.0])
    c = R_FLOOR_CAMERA @ np.median(P[ok, int(Joint.HIP_CENTER)], axis=0)
    feet = P[ok][:, [int(Joint.FOOT_LEFT), int(Joint.FOOT_RIGHT), int(Joint.ANKLE_LEFT), int(Joint.ANKLE_RIGHT)]]
    floor = float(np.median(feet[..., 1].min(axis=1)))
    return np.array([-c[0], OPERATOR_OFFSET_Y_M - c[1], -floor])


class Ros2Encoder:
    """Builds the messages of the table above for ``robot`` and serialises them to CDR.

    Not thread-safe (its :class:`RobotFrames` has one ``MjData``): one encoder per thread."""

    def __init__(self, robot: RobotModel) -> None:
        self.robot = robot
        self.store = typestore()
        self.frames = RobotFrames(robot)
        T = self.store.types
        self._Time = T["builtin_interfaces/msg/Time"]
        self._Duration = T["builtin_interfaces/msg/Duration"]
        self._Header = T["std_msgs/msg/Header"]
        self._JointState = T["sensor_msgs/msg/JointState"]
        self._TF = T["tf2_msgs/msg/TFMessage"]
        self._TS = T["geometry_msgs/msg/TransformStamped"]
        self._Transform = T["geometry_msgs/msg/Transform"]
        self._Vector3 = T["geometry_msgs/msg/Vector3"]
        self._Quat = T["geometry_msgs/msg/Quaternion"]
        self._Point = T["geometry_msgs/msg/Point"]
        self._Point32 = T["geometry_msgs/msg/Point32"]
        self._Pose = T["geometry_msgs/msg/Pose"]
        self._PointStamped = T["geometry_msgs/msg/PointStamped"]
        self._Polygon = T["geometry_msgs/msg/Polygon"]
        self._PolygonStamped = T["geometry_msgs/msg/PolygonStamped"]
        self._Float64 = T["std_msgs/msg/Float64"]
        self._UInt8 = T["std_msgs/msg/UInt8"]
        self._String = T["std_msgs/msg/String"]
        self._Color = T["std_msgs/msg/ColorRGBA"]
        self._Marker = T["visualization_msgs/msg/Marker"]
        self._MarkerArray = T["visualization_msgs/msg/MarkerArray"]
        self._CompressedImage = T["sensor_msgs/msg/CompressedImage"]
        self._MeshFile = T["visualization_msgs/msg/MeshFile"]
        self.names = list(robot.joint_names)
        self._tf_writer = TFWriter([(parent, child) for child, parent in self.frames.frames])

    # ----------------------------------------------------------------------------------------------- pieces

    def _stamp(self, t_ns: int) -> Any:
        return self._Time(sec=int(t_ns // 1_000_000_000), nanosec=int(t_ns % 1_000_000_000))

    def _header(self, t_ns: int, frame: str = "") -> Any:
        return self._Header(stamp=self._stamp(t_ns), frame_id=frame)

    def _ts(self, t_ns: int, parent: str, child: str, p: Sequence[float], q: Sequence[float]) -> Any:
        return self._TS(
            header=self._header(t_ns, parent),
            child_frame_id=child,
            transform=self._Transform(
                translation=self._Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                rotation=self._Quat(x=float(q[1]), y=float(q[2]), z=float(q[3]), w=float(q[0])),
            ),
        )

    def serialize(self, msg: Any, topic: str) -> bytes:
        return bytes(self.store.serialize_cdr(msg, TOPICS[topic][0]))

    # ------------------------------------------------------------------------------------------------ latched

    def static(self, t_ns: int, camera_xyz: FloatArray | None = None) -> list[tuple[str, bytes]]:
        """``/tf_static`` (the sites; the ``camera`` frame at ``camera_xyz`` when given) and
        ``/robot_description``."""
        from kinemimic.ros2.urdf import robot_urdf

        tfs = [self._ts(t_ns, parent, name, p, q) for name, parent, p, q in self.frames.sites]
        if camera_xyz is not None:
            import mujoco

            quat = np.empty(4)
            mujoco.mju_mat2Quat(quat, R_FLOOR_CAMERA.reshape(-1))
            tfs.append(self._ts(t_ns, FLOOR_FRAME, CAMERA_FRAME, camera_xyz, quat))
        urdf = robot_urdf(self.robot, self.frames)
        return [
            (TF_STATIC, self.serialize(self._TF(transforms=tfs), TF_STATIC)),
            (ROBOT_DESCRIPTION, self.serialize(self._String(data=urdf), ROBOT_DESCRIPTION)),
        ]

    # --------------------------------------------------------------------------------------------- per frame

    def joint_state(self, t_ns: int, q: FloatArray, qd: FloatArray | None) -> bytes:
        msg = self._JointState(
            header=self._header(t_ns),
            name=self.names,
            position=np.asarray(q, np.float64).copy(),
            velocity=np.zeros(0) if qd is None else np.asarray(qd, np.float64).copy(),
            effort=np.zeros(0),
        )
        return self.serialize(msg, JOINT_STATES)

    def frame(
        self,
        t_ns: int,
        q: FloatArray,
        qd: FloatArray | None = None,
        stability: int = 0,
        skeleton: FloatArray | None = None,
        skeleton_state: NDArray[np.int8] | None = None,
    ) -> list[tuple[str, bytes]]:
        """The messages of one frame at ``t_ns`` (ns): joint states, ``/tf``, the balance topics and, with a
        ``skeleton`` (20, 3) m camera frame, the skeleton markers."""
        pose = self.frames.poses(q)
        c = pose.com_floor
        poly = [self._Point32(x=float(x), y=float(y), z=0.0) for x, y in pose.polygon]
        out = [
            (JOINT_STATES, self.joint_state(t_ns, q, qd)),
            (TF, self._tf_writer.write(t_ns, pose.translation, pose.rotation)),
            (
                COM,
                self.serialize(
                    self._PointStamped(
                        header=self._header(t_ns, FLOOR_FRAME),
                        point=self._Point(x=float(c[0]), y=float(c[1]), z=float(c[2])),
                    ),
                    COM,
                ),
            ),
            (MARGIN, self.serialize(self._Float64(data=float(pose.margin_m)), MARGIN)),
            (SUPPORT, self.serialize(self._UInt8(data=int(pose.support)), SUPPORT)),
            (STABILITY, self.serialize(self._UInt8(data=int(stability)), STABILITY)),
            (
                POLYGON,
                self.serialize(
                    self._PolygonStamped(header=self._header(t_ns, FLOOR_FRAME), polygon=self._Polygon(points=poly)),
                    POLYGON,
                ),
            ),
        ]
        if skeleton is not None:
            out.append((SKELETON, self.skeleton_markers(t_ns, skeleton, skeleton_state)))
        return out

    def _marker(self, t_ns: int, mid: int, kind: int, action: int, scale: float, points: list[Any],
                colors: list[Any]) -> Any:  # fmt: skip
        return self._Marker(
            header=self._header(t_ns, CAMERA_FRAME),
            ns="skeleton",
            id=mid,
            type=kind,
            action=action,
            pose=self._Pose(
                position=self._Point(x=0.0, y=0.0, z=0.0), orientation=self._Quat(x=0.0, y=0.0, z=0.0, w=1.0)
            ),
            scale=self._Vector3(x=scale, y=scale, z=scale),
            color=self._Color(r=1.0, g=1.0, b=1.0, a=1.0),
            lifetime=self._Duration(sec=0, nanosec=0),
            frame_locked=False,
            points=points,
            colors=colors,
            texture_resource="",
            texture=self._CompressedImage(header=self._header(0), format="", data=np.zeros(0, np.uint8)),
            uv_coordinates=[],
            text="",
            mesh_resource="",
            mesh_file=self._MeshFile(filename="", data=np.zeros(0, np.uint8)),
            mesh_use_embedded_materials=False,
        )

    def skeleton_markers(self, t_ns: int, positions: FloatArray, state: NDArray[np.int8] | None) -> bytes:
        """``/kinemimic/skeleton``: a sphere list of the seen joints (green tracked, amber inferred) and a line
        list of the bones between them, in the ``camera`` frame; a DELETEALL when no joint is seen."""
        P = np.asarray(positions, np.float64).reshape(20, 3)
        st = np.full(20, TRACKED, np.int8) if state is None else np.asarray(state, np.int8).reshape(20)
        seen = st > 0
        M = self._Marker
        if not seen.any():
            gone = self._marker(t_ns, 0, M.SPHERE_LIST, M.DELETEALL, 1.0, [], [])
            return self.serialize(self._MarkerArray(markers=[gone]), SKELETON)
        green = self._Color(r=0.2, g=0.85, b=0.3, a=1.0)
        amber = self._Color(r=1.0, g=0.7, b=0.1, a=1.0)

        def pt(i: int) -> Any:
            return self._Point(x=float(P[i, 0]), y=float(P[i, 1]), z=float(P[i, 2]))

        idx = np.flatnonzero(seen)
        joints = self._marker(
            t_ns, 0, M.SPHERE_LIST, M.ADD, 0.05, [pt(i) for i in idx],
            [green if st[i] == TRACKED else amber for i in idx],
        )  # fmt: skip
        pts, cols = [], []
        for a, b in BONES:
            if seen[a] and seen[b]:
                pts += [pt(a), pt(b)]
                c = green if st[a] == TRACKED and st[b] == TRACKED else amber
                cols += [c, c]
        bones = self._marker(t_ns, 1, M.LINE_LIST, M.ADD, 0.02, pts, cols)
        return self.serialize(self._MarkerArray(markers=[joints, bones]), SKELETON)


def joint_velocities(t: FloatArray, q: FloatArray) -> FloatArray:
    """Joint velocities (T, n) rad/s of ``q`` (T, n) at times ``t`` (T,) s (central differences)."""
    if len(t) < 2:
        return np.zeros_like(q)
    return np.gradient(q, t, axis=0)


__all__ = ["TOPICS", "Ros2Encoder", "camera_placement", "joint_velocities", "typestore", "INFERRED"]
