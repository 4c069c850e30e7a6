"""Motions as rosbag2 bags (MCAP storage, ROS 2 CDR) and back.

:func:`write_bag` writes a :class:`~kinemimic.motion.Motion` as the topics of :mod:`kinemimic.ros2.messages`,
each message stamped (header and log time) with the motion's own time ``t`` plus ``start_s``: to ``OUT.mcap``
a single MCAP file (``ros2 bag play OUT.mcap``, Foxglove), to a path without an extension a rosbag2 folder
(``metadata.yaml`` and the ``.mcap`` beside it) as ``ros2 bag record`` leaves it. Nothing is left at the target
unless the whole bag was written (a temporary name beside it, renamed).

:func:`read_motion` reads a ``sensor_msgs/msg/JointState`` stream back into a motion of a given robot.
"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from kinemimic.errors import ConfigError, InputFormatError, MissingExtraError
from kinemimic.motion import Motion
from kinemimic.robot.model import RobotModel
from kinemimic.ros2 import messages as M

FloatArray = NDArray[np.float64]

BAG_VERSION = 8  # rosbag2's metadata version of Jazzy, read by Humble and later


def is_bag_path(path: str | Path) -> bool:
    """True for outputs a bag writer takes: ``*.mcap`` or a path without an extension (a rosbag2 folder)."""
    p = Path(path)
    return p.suffix.lower() == ".mcap" or p.suffix == ""


def _qos(latched: bool, depth: int) -> Any:
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    zero = QosTime(0, 0)
    return Qos(
        QosHistory.KEEP_LAST, depth, QosReliability.RELIABLE,
        QosDurability.TRANSIENT_LOCAL if latched else QosDurability.VOLATILE,
        zero, zero, QosLiveliness.AUTOMATIC, zero, False,
    )  # fmt: skip


def write_bag(motion: Motion, robot: RobotModel, out: str | Path, start_s: float = 0.0) -> dict[str, Any]:
    """Write ``motion`` (of ``robot``) to ``out`` (``.mcap`` file or rosbag2 folder); returns a summary
    (path, frames, messages per topic, seconds taken)."""
    import time

    try:
        from rosbags.rosbag2 import StoragePlugin, Writer
    except ImportError:
        raise MissingExtraError("rosbags", "ros") from None
    out = Path(out)
    if not is_bag_path(out):
        raise ConfigError(f"-o {out}: a bag is OUT.mcap or a folder name without an extension")
    if motion.joint_names != robot.joint_names:
        raise ConfigError(f"robot {robot.name}: the motion's joints are not this robot's")
    folder = out.suffix == ""
    if folder and out.exists():
        raise ConfigError(f"-o {out}: exists already; a rosbag2 folder is not overwritten")
    if out.is_dir():
        raise ConfigError(f"-o {out}: is a directory")
    c0 = time.perf_counter()
    enc = M.Ros2Encoder(robot)
    t_ns = np.round((motion.t + float(start_s)) * 1e9).astype(np.int64)
    if len(t_ns) and t_ns[0] < 0:
        raise ConfigError(f"--start {start_s}: the bag's times must not be negative")
    qd = M.joint_velocities(motion.t, motion.q)
    sk = motion.skeleton
    camera = M.camera_placement(sk, motion.skeleton_state) if sk is not None else None
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp_root = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    bag_dir = tmp_root / (out.stem if not folder else out.name)
    counts: dict[str, int] = {}
    try:
        writer = Writer(bag_dir, version=BAG_VERSION, storage_plugin=StoragePlugin.MCAP)
        writer.set_custom_data("kinemimic.robot", robot.name)
        writer.set_custom_data("kinemimic.source", motion.source)
        writer.open()
        try:
            conns = {}
            for topic, (msgtype, latched) in M.TOPICS.items():
                if topic == M.SKELETON and sk is None:
                    continue
                depth = 1 if latched else (100 if topic == M.TF else 10)
                conns[topic] = writer.add_connection(
                    topic, msgtype, typestore=enc.store, offered_qos_profiles=[_qos(latched, depth)]
                )

            def put(topic: str, stamp: int, data: bytes) -> None:
                writer.write(conns[topic], stamp, data)
                counts[topic] = counts.get(topic, 0) + 1

            t_first = int(t_ns[0]) if len(t_ns) else 0
            for topic, data in enc.static(t_first, camera):
                put(topic, t_first, data)
            st = motion.stability
            for i in range(len(motion)):
                stamp = int(t_ns[i])
                frame = enc.frame(
                    stamp, motion.q[i], qd[i], int(st[i]),
                    None if sk is None else sk[i], None if sk is None else motion.skeleton_state[i],
                )  # fmt: skip
                for topic, data in frame:
                    put(topic, stamp, data)
        except BaseException:
            writer.abort()
            raise
        writer.close()
        if folder:
            bag_dir.replace(out)
        else:
            (bag_dir / f"{bag_dir.name}.mcap").replace(out)
    finally:
        shutil.rmtree(tmp_root, ignore_errors=True)
    return {
        "output": str(out),
        "frames": len(motion),
        "messages": counts,
        "seconds": time.perf_counter() - c0,
    }


# ---------------------------------------------------------------------------------------------------- reading


def read_motion(path: str | Path, robot: RobotModel, topic: str = M.JOINT_STATES, mode: str = "show") -> Motion:
    """The ``sensor_msgs/msg/JointState`` stream on ``topic`` of the bag at ``path`` (an ``.mcap`` file or a
    rosbag2 folder) as a motion of ``robot``: ``t`` from the header stamps (the log times where stamps are
    all zero), from 0; a message naming only some joints updates those (a frame is kept once every joint
    of the robot has been named). Faults (no such topic, another type, names the robot lacks or a joint it
    never names, a damaged file) raise :class:`InputFormatError`."""
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.rosbag2.errors import ReaderError
    except ImportError:
        raise MissingExtraError("rosbags", "ros") from None
    path = Path(path)
    if not path.exists():
        raise InputFormatError(path, None, "no such file or folder")
    store = M.typestore()
    stamps: list[int] = []
    logs: list[int] = []
    rows: list[FloatArray] = []
    index = {n: i for i, n in enumerate(robot.joint_names)}
    try:
        with AnyReader([path], default_typestore=store) as reader:
            conns = [c for c in reader.connections if c.topic == topic]
            if not conns:
                have = sorted({c.topic for c in reader.connections})
                raise InputFormatError(path, None, f"no topic {topic!r} (the bag has {', '.join(have) or 'none'})")
            wrong = [c.msgtype for c in conns if c.msgtype != "sensor_msgs/msg/JointState"]
            if wrong:
                raise InputFormatError(path, None, f"{topic} is {wrong[0]}, not sensor_msgs/msg/JointState")
            current = np.full(robot.n, np.nan)
            unknown: set[str] = set()
            for conn, t_log, raw in reader.messages(connections=conns):
                msg = reader.deserialize(raw, conn.msgtype)
                names = list(msg.name)
                pos = np.asarray(msg.position, np.float64)
                if len(pos) != len(names):
                    raise InputFormatError(path, None, f"{topic}: a message has {len(names)} names and "
                                           f"{len(pos)} positions")  # fmt: skip
                for n, v in zip(names, pos, strict=True):
                    i = index.get(n)
                    if i is None:
                        unknown.add(n)
                    else:
                        current[i] = v
                if unknown:
                    continue
                if np.isnan(current).any():
                    continue
                stamps.append(int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec))
                logs.append(int(t_log))
                rows.append(current.copy())
    except InputFormatError:
        raise
    except (ReaderError, OSError, ValueError, KeyError, IndexError, EOFError) as exc:
        text = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise InputFormatError(path, None, f"not a readable rosbag2 bag: {text}") from None
    except Exception as exc:  # rosbags' other reader errors (AnyReaderError, struct.error on a cut file)
        text = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise InputFormatError(path, None, f"not a readable rosbag2 bag: {type(exc).__name__}: {text}") from None
    if unknown:
        raise InputFormatError(
            path, None,
            f"{topic} names joints robot {robot.name!r} does not have: {', '.join(sorted(unknown))} "
            f"(its joints: {', '.join(robot.joint_names)}); choose the robot with --robot",
        )  # fmt: skip
    if not rows:
        raise InputFormatError(path, None, f"{topic}: no message names every joint of robot {robot.name!r}"
                               if stamps == [] else f"{topic}: no messages")  # fmt: skip
    ns = np.array(stamps if any(stamps) else logs, np.int64)
    q = np.array(rows)
    keep = np.ones(len(ns), bool)
    keep[:-1] = ns[1:] > ns[:-1]  # a repeated stamp: the last message of it counts
    if np.any(ns[1:] < ns[:-1]):
        order = np.argsort(ns, kind="stable")
        ns, q = ns[order], q[order]
        keep = np.ones(len(ns), bool)
        keep[:-1] = ns[1:] > ns[:-1]
    ns, q = ns[keep], q[keep]
    if not np.all(np.isfinite(q)):
        raise InputFormatError(path, None, f"{topic}: positions hold NaN or inf")
    t = (ns - ns[0]) / 1e9
    fps = float(1.0 / np.median(np.diff(t))) if len(t) > 1 else 50.0
    com, _ = robot.com_and_anchors(q, np.zeros(0, np.int64))
    return Motion(
        t=t, q=q, joint_names=robot.joint_names, fps=fps, robot=robot.name, mode=mode, com=com,
        source=str(path), meta={"kind": "rosbag2", "topic": topic, "start_ns": int(ns[0])},
    )  # fmt: skip
