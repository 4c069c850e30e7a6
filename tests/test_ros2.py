"""ROS 2 and Foxglove: a retargeted real recording exported as a rosbag2 MCAP bag and read back with real
readers (``rosbags`` with its ROS 2 type store, the ``mcap`` library and its ROS 2 decoder), imported back
into a motion, bad bags refused, and the live Foxglove sink spoken to over its WebSocket protocol."""

from __future__ import annotations

import asyncio
import json
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rosbags")
pytest.importorskip("mcap")

from kinemimic.cli import main  # noqa: E402
from kinemimic.motion import Motion  # noqa: E402
from kinemimic.robot import RobotModel  # noqa: E402

RECORDING = "P3_2_6A_p11.csv"  # MSRC-12, 744 frames


@pytest.fixture(scope="module")
def robot() -> RobotModel:
    return RobotModel.load("mbot")


@pytest.fixture(scope="module")
def exported(shared: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A real recording retargeted (keeping its skeleton), then exported as one MCAP file and as a folder."""
    d = tmp_path_factory.mktemp("bag")
    npz = d / "motion.npz"
    assert main(["retarget", str(shared / "data" / "msrc12" / RECORDING), "-o", str(npz), "--keep-skeleton"]) == 0
    assert main(["export", str(npz), "-o", str(d / "motion.mcap")]) == 0
    assert main(["export", str(npz), "-o", str(d / "motion_bag")]) == 0
    return {"npz": npz, "mcap": d / "motion.mcap", "folder": d / "motion_bag", "dir": d}


def read_topic(path: Path, topic: str) -> list[tuple[int, object]]:
    """(log time ns, message) of ``topic``, read and deserialised by rosbags alone."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    out = []
    with Reader(path) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        for conn, t, raw in reader.messages(connections=conns):
            out.append((t, store.deserialize_cdr(raw, conn.msgtype)))
    return out


def stamp_ns(msg: object) -> int:
    s = msg.header.stamp  # type: ignore[attr-defined]
    return int(s.sec) * 1_000_000_000 + int(s.nanosec)


# ------------------------------------------------------------------------------------------------ bags out


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["mcap", "folder"])
def test_joint_states_read_back_equal_the_motion(exported: dict[str, Path], robot: RobotModel, kind: str) -> None:
    motion = Motion.load(exported["npz"])
    msgs = read_topic(exported[kind], "/joint_states")
    assert len(msgs) == len(motion)
    want_ns = np.round(motion.t * 1e9).astype(np.int64)
    assert [t for t, _ in msgs] == want_ns.tolist()  # log times: the motion's own
    assert [stamp_ns(m) for _, m in msgs] == want_ns.tolist()  # header stamps too
    for _, m in msgs:
        assert list(m.name) == list(robot.joint_names)  # type: ignore[attr-defined]
    q = np.array([m.position for _, m in msgs])  # type: ignore[attr-defined]
    np.testing.assert_array_equal(q, motion.q)
    qd = np.array([m.velocity for _, m in msgs])  # type: ignore[attr-defined]
    np.testing.assert_allclose(qd, np.gradient(motion.q, motion.t, axis=0), atol=1e-9)


def _rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``v`` (3,) rotated by the unit quaternion ``q`` (x, y, z, w)."""
    u, w = q[:3], q[3]
    return v + 2.0 * np.cross(u, np.cross(u, v) + w * v)


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of quaternions (x, y, z, w)."""
    (ax, ay, az, aw), (bx, by, bz, bw) = a, b
    return np.array([
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ])  # fmt: skip


def _compose(chain: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """Position of the last frame of ``chain`` (translation (3,), quaternion x y z w per link) in the first."""
    R = np.array([0.0, 0.0, 0.0, 1.0])
    p = np.zeros(3)
    for t, q in chain:
        p = p + _rotate(R, t)
        R = _qmul(R, q)
    return p


def _tf(ts: object) -> tuple[str, str, np.ndarray, np.ndarray]:
    tr = ts.transform  # type: ignore[attr-defined]
    return (
        ts.header.frame_id,  # type: ignore[attr-defined]
        ts.child_frame_id,  # type: ignore[attr-defined]
        np.array([tr.translation.x, tr.translation.y, tr.translation.z]),
        np.array([tr.rotation.x, tr.rotation.y, tr.rotation.z, tr.rotation.w]),
    )


@pytest.mark.slow
def test_tf_of_the_hands_equals_forward_kinematics(exported: dict[str, Path], robot: RobotModel) -> None:
    motion = Motion.load(exported["npz"])
    static = read_topic(exported["mcap"], "/tf_static")
    assert len(static) == 1
    fixed = {c: (p, t, q) for p, c, t, q in map(_tf, static[0][1].transforms)}  # type: ignore[attr-defined]
    assert fixed["camera"][0] == "world"  # the skeleton's frame is placed in the floor frame
    tf = read_topic(exported["mcap"], "/tf")
    assert len(tf) == len(motion)
    for i in range(0, len(motion), 97):
        t_ns, msg = tf[i]
        links = {c: (p, t, q) for p, c, t, q in map(_tf, msg.transforms)}  # type: ignore[attr-defined]
        assert all(stamp_ns(ts) == t_ns for ts in msg.transforms)  # type: ignore[attr-defined]
        links.update(fixed)
        q = motion.q[i]
        root = robot.model.body(robot.root_body).name
        assert links[root][0] == "world"
        for hand in ("l_hand", "r_hand"):
            # down the tree from the root body: the robot frame of kinemimic's forward kinematics
            assert np.allclose(_compose(_chain(links, hand, root)), robot.site(hand, q), atol=1e-9)
        # and the robot stands on the floor: its lower sole at z = 0, flat
        soles = {k: _compose(_chain(links, k, "world")) for k in ("l_sole", "r_sole")}
        low = min(soles, key=lambda k: soles[k][2])
        assert abs(soles[low][2]) < 1e-9
        up = _rotate(_orientation(_chain(links, low, "world")), np.array([0.0, 0.0, 1.0]))
        np.testing.assert_allclose(up, [0.0, 0.0, 1.0], atol=1e-9)


def _chain(links: dict, frame: str, top: str) -> list[tuple[np.ndarray, np.ndarray]]:
    """The transforms from ``top`` down to ``frame`` (walking the tree up from ``frame``)."""
    chain = []
    while frame != top:
        parent, t, rq = links[frame]
        chain.append((t, rq))
        frame = parent
    return chain[::-1]


def _orientation(chain: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    R = np.array([0.0, 0.0, 0.0, 1.0])
    for _, q in chain:
        R = _qmul(R, q)
    return R


@pytest.mark.slow
def test_skeleton_and_balance_topics(exported: dict[str, Path], robot: RobotModel) -> None:
    motion = Motion.load(exported["npz"])
    assert motion.skeleton is not None and motion.skeleton.shape == (len(motion), 20, 3)
    markers = read_topic(exported["mcap"], "/kinemimic/skeleton")
    assert len(markers) == len(motion)
    i = int(np.flatnonzero((motion.skeleton_state > 0).all(axis=1))[0])
    joints = markers[i][1].markers[0]  # type: ignore[attr-defined]
    assert joints.header.frame_id == "camera" and joints.type == joints.SPHERE_LIST
    pts = np.array([[p.x, p.y, p.z] for p in joints.points])
    np.testing.assert_allclose(pts, motion.skeleton[i], atol=1e-12)  # the sensor's data, as recorded
    com = read_topic(exported["mcap"], "/kinemimic/balance/com")
    margin = read_topic(exported["mcap"], "/kinemimic/balance/margin")
    support = read_topic(exported["mcap"], "/kinemimic/balance/support")
    assert len(com) == len(margin) == len(support) == len(motion)
    c = np.array([[m.point.x, m.point.y, m.point.z] for _, m in com])  # type: ignore[attr-defined]
    tf = read_topic(exported["mcap"], "/tf")
    root = robot.model.body(robot.root_body).name
    for i in range(0, len(motion), 50):
        ts = next(x for x in tf[i][1].transforms if x.child_frame_id == root)  # type: ignore[attr-defined]
        _, _, t, rq = _tf(ts)
        inv = rq * np.array([-1.0, -1.0, -1.0, 1.0])
        # the COM by the model's masses at the pose, in the robot (root) frame
        np.testing.assert_allclose(_rotate(inv, c[i] - t), robot.com(motion.q[i]), atol=1e-9)
    assert np.median([m.data for _, m in margin]) > 0  # type: ignore[attr-defined]  # balanced: inside
    assert {int(m.data) for _, m in support} <= {0, 1, 2}  # type: ignore[attr-defined]
    desc = read_topic(exported["mcap"], "/robot_description")
    assert len(desc) == 1
    import xml.etree.ElementTree as ET

    urdf = ET.fromstring(desc[0][1].data)  # type: ignore[attr-defined]
    links = {e.get("name") for e in urdf.iter("link")}
    frames = {ts.child_frame_id for ts in tf[0][1].transforms}  # type: ignore[attr-defined]
    assert frames <= links  # the description draws on the /tf frames
    revolute = {e.get("name") for e in urdf.iter("joint") if e.get("type") == "revolute"}
    assert revolute == set(robot.joint_names)  # and names the /joint_states joints
    children = [e.find("child").get("link") for e in urdf.iter("joint")]  # type: ignore[union-attr]
    assert len(children) == len(set(children)) == len(links) - 1  # a tree: one root, one parent each


@pytest.mark.slow
def test_mcap_passes_the_mcap_librarys_validation(exported: dict[str, Path]) -> None:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with exported["mcap"].open("rb") as fh:
        reader = make_reader(fh, validate_crcs=True, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.chunk_indexes and all(ci.message_index_offsets for ci in summary.chunk_indexes)
        assert reader.get_header().profile == "ros2"
        topics = {ch.topic: ch for ch in summary.channels.values()}
        for ch in summary.channels.values():
            assert ch.message_encoding == "cdr"
            schema = summary.schemas[ch.schema_id]
            assert schema.encoding == "ros2msg" and schema.data
        counts: dict[str, int] = {}
        for _schema, channel, _message, decoded in reader.iter_decoded_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            assert decoded is not None
        stats = {summary.channels[c].topic: n for c, n in summary.statistics.channel_message_counts.items()}
        assert counts == stats and sum(counts.values()) == summary.statistics.message_count
    n = len(Motion.load(exported["npz"]))
    assert counts["/joint_states"] == counts["/tf"] == n and counts["/tf_static"] == 1
    assert set(topics) >= {"/joint_states", "/tf", "/tf_static", "/kinemimic/skeleton", "/kinemimic/balance/com"}
    # the folder form: metadata.yaml beside the MCAP, as ros2 bag record leaves it
    from ruamel.yaml import YAML

    meta = YAML(typ="safe").load((exported["folder"] / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["storage_identifier"] == "mcap"
    assert all((exported["folder"] / f).is_file() for f in meta["relative_file_paths"])
    assert {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]} == counts


# ------------------------------------------------------------------------------------------------- bags in


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["mcap", "folder"])
def test_import_gives_the_motion_back(exported: dict[str, Path], tmp_path: Path, kind: str) -> None:
    out = tmp_path / "back.npz"
    assert main(["import", str(exported[kind]), "-o", str(out), "--robot", "mbot"]) == 0
    back, motion = Motion.load(out), Motion.load(exported["npz"])
    assert back.joint_names == motion.joint_names and back.robot == motion.robot
    np.testing.assert_array_equal(back.q, motion.q)
    np.testing.assert_allclose(back.t, motion.t, atol=1e-9)
    assert back.fps == pytest.approx(motion.fps, rel=0.01)


def _cli(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    code = main(argv)
    return code, capsys.readouterr().err


@pytest.mark.slow
def test_bad_bags_one_line_exit_2_nothing_written(
    exported: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out.npz"
    code, err = _cli(["import", str(exported["mcap"]), "-o", str(out), "--robot", "mbot", "--topic", "/nope"], capsys)
    assert code == 2 and err.count("\n") == 1 and "/nope" in err and "/joint_states" in err
    code, err = _cli(["import", str(exported["mcap"]), "-o", str(out), "--robot", "op3"], capsys)
    assert code == 2 and err.count("\n") == 1 and "does not have" in err and "l_knee" in err
    cut = tmp_path / "cut.mcap"
    data = exported["mcap"].read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    code, err = _cli(["import", str(cut), "-o", str(out), "--robot", "mbot"], capsys)
    assert code == 2 and err.count("\n") == 1 and "cut.mcap" in err
    assert not out.exists()
    # a rosbag2 folder is never overwritten, and nothing is left beside it
    code, err = _cli(["export", str(exported["npz"]), "-o", str(exported["folder"])], capsys)
    assert code == 2 and err.count("\n") == 1 and "exists" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cut.mcap"]
    assert not [p for p in exported["dir"].iterdir() if p.name.startswith(".")]


# ------------------------------------------------------------------------------------------------ live view


class _Viewer:
    """A Foxglove WebSocket client (its own thread): subscribes to ``topics`` and keeps the deserialised
    messages; with ``stall`` it subscribes to every channel and then never reads again."""

    def __init__(self, port: int, topics: tuple[str, ...] = ("/joint_states",), stall: bool = False) -> None:
        self.port, self.topics, self.stall = port, topics, stall
        self.received: list[tuple[str, int, object]] = []
        self.subscribed = threading.Event()
        self._done = threading.Event()
        self.subprotocol: str | None = None
        self._thread = threading.Thread(target=lambda: asyncio.run(self._main()), daemon=True)
        self._thread.start()

    async def _main(self) -> None:
        import websockets
        from rosbags.typesys import Stores, get_typestore

        store = get_typestore(Stores.ROS2_HUMBLE)
        for _ in range(100):
            try:
                ws = await websockets.connect(
                    f"ws://127.0.0.1:{self.port}", subprotocols=["foxglove.sdk.v1"], max_queue=1 if self.stall else 16
                )
                break
            except OSError:
                await asyncio.sleep(0.1)
        self.subprotocol = ws.subprotocol
        channels: dict[int, dict] = {}
        async for raw in ws:
            if isinstance(raw, str):
                msg = json.loads(raw)
                if msg["op"] == "advertise":
                    for ch in msg["channels"]:
                        channels[ch["id"]] = ch
                    subs = [
                        {"id": cid, "channelId": cid}
                        for cid, ch in channels.items()
                        if self.stall or ch["topic"] in self.topics
                    ]
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                    self.subscribed.set()
                    if self.stall:
                        await asyncio.get_running_loop().run_in_executor(None, self._done.wait)
                        return
                continue
            assert raw[0] == 1  # message data
            sub, t_ns = struct.unpack_from("<IQ", raw, 1)
            ch = channels[sub]
            self.received.append((ch["topic"], t_ns, store.deserialize_cdr(raw[13:], ch["schemaName"])))
            if self._done.is_set():
                break
        await ws.close()

    def close(self) -> None:
        self._done.set()
        self._thread.join(5)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class WorkClock:
    """A test clock that waits in real time but counts a wait as ending on time: the OS waking the loop late
    (a loaded machine) is not counted, the loop's own work (the sinks' ``send`` in it) is, so ticks are
    missed only when that work overruns a period."""

    def __init__(self) -> None:
        self._t = 0.0
        self._mark = time.perf_counter()
        self._lock = threading.Lock()

    def now(self) -> float:
        with self._lock:
            return self._t + (time.perf_counter() - self._mark)

    def sleep_until(self, t: float) -> None:
        wait = t - self.now()
        if wait <= 0:
            return
        time.sleep(wait)
        with self._lock:
            self._t = float(t)
            self._mark = time.perf_counter()


@pytest.mark.slow
def test_live_sink_publishes_the_loops_commands_and_a_stalled_viewer_costs_nothing(
    shared: Path, robot: RobotModel
) -> None:
    pytest.importorskip("foxglove")
    pytest.importorskip("websockets")
    from kinemimic.pipeline import Pipeline
    from kinemimic.ros2.live import FoxgloveSink
    from kinemimic.runtime import ListSink, OperatorSettings, Runtime, RuntimeSettings
    from kinemimic.runtime.skeleton_tap import tap_skeletons
    from kinemimic.sources import load
    from kinemimic.sources.live import ScriptedSource

    clock = WorkClock()
    seq = load(shared / "data" / "msrc12" / RECORDING)
    fox = FoxgloveSink(robot, 0, clock=clock)
    viewer, stalled = _Viewer(fox.port), _Viewer(fox.port, stall=True)
    try:
        assert viewer.subscribed.wait(10) and stalled.subscribed.wait(10)
        assert viewer.subprotocol == "foxglove.sdk.v1"
        time.sleep(0.5)  # the server has taken the subscriptions
        t0 = clock.now()  # 5 s of the recording, as it arrives from now on
        frames = [(t0 + i / 30.0, [s]) for i, s in enumerate(list(seq)[:150])]
        sent = ListSink(clock)
        sinks = [fox, sent]
        rt = Runtime(
            tap_skeletons(Pipeline(robot), sinks),
            ScriptedSource(frames, clock),
            sinks,
            clock=clock,
            settings=RuntimeSettings(operator=OperatorSettings(policy="first")),
        )
        rt.run()  # the sinks are closed at the end: the last command is published first
        time.sleep(0.5)
    finally:
        viewer.close()
        stalled.close()
    st = rt.stats()
    assert st["missed_ticks"] == 0
    assert fox.report()["errors"] == 0 and fox.published + fox.replaced + fox.unwatched == len(sent.commands)
    by_stamp = {fox.stamp_ns(c.t): c for c in sent.commands}
    js = [(t, m) for topic, t, m in viewer.received if topic == "/joint_states"]
    assert js, "the viewer got no joint states"
    for t_log, msg in js:
        cmd = by_stamp[stamp_ns(msg)]  # every message is a command the loop sent, at its tick's stamp
        assert t_log == stamp_ns(msg)
        assert list(msg.name) == list(robot.joint_names)  # type: ignore[attr-defined]
        np.testing.assert_array_equal(msg.position, cmd.q)  # type: ignore[attr-defined]
    assert stamp_ns(js[-1][1]) == fox.stamp_ns(sent.commands[-1].t)  # the final pose is not lost
    moving = [m for _, m in js if np.ptp(m.position) > 0.1]  # type: ignore[attr-defined]
    assert moving, "the robot never left its standing pose in the viewer"


@pytest.mark.slow
def test_run_cli_serves_foxglove(shared: Path, tmp_path: Path) -> None:
    pytest.importorskip("foxglove")
    pytest.importorskip("websockets")
    port = _free_port()
    rec = shared / "data" / "msrc12" / RECORDING
    out = tmp_path / "sent.npz"
    stats = tmp_path / "stats.json"
    proc = subprocess.Popen(
        [sys.executable, "-m", "kinemimic.cli", "run", "--source", f"file:{rec}", "--sink", f"foxglove:{port}",
         "--sink", f"file:{out}", "--operator", "first", "--duration", "4", "--stats-json", str(stats)],
        stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    viewer = _Viewer(port, topics=("/joint_states", "/tf", "/tf_static", "/robot_description"))
    stalled = _Viewer(port, stall=True)
    try:
        _, err = proc.communicate(timeout=120)
    finally:
        viewer.close()
        stalled.close()
    assert proc.returncode == 0, err
    assert f"ws://127.0.0.1:{port}" in err  # the address to connect to
    sent = Motion.load(out)
    js = [m for topic, _, m in viewer.received if topic == "/joint_states"]
    assert js
    q_sent = {tuple(q) for q in sent.q}
    assert all(tuple(m.position) in q_sent for m in js)  # type: ignore[attr-defined]
    topics = {topic for topic, _, _ in viewer.received}
    assert {"/tf", "/tf_static", "/robot_description"} <= topics
    summary = json.loads(stats.read_text())
    assert summary["reason"] == "duration"
    fox = next(s for s in summary["sinks"] if s["sink"] == "foxglove")
    assert fox["errors"] == 0 and fox["published"] > 0


def test_foxglove_sink_spec_errors(robot: RobotModel) -> None:
    from kinemimic.errors import ConfigError
    from kinemimic.sinks import parse_sink

    with pytest.raises(ConfigError, match="port number"):
        parse_sink("foxglove:notaport", robot)
    with pytest.raises(ConfigError, match="port number"):
        parse_sink("foxglove:70000", robot)


def test_old_motion_files_load_without_a_skeleton(tmp_path: Path, robot: RobotModel) -> None:
    t = np.arange(5) / 50.0
    m = Motion(t=t, q=np.zeros((5, robot.n)), joint_names=robot.joint_names, fps=50.0, robot=robot.name)
    back = Motion.load(m.save(tmp_path / "a.npz"))
    assert back.skeleton is None and back.skeleton_state is None
    sk = np.random.default_rng(0).normal(size=(5, 20, 3))
    m2 = Motion.load(
        Motion(t=t, q=m.q, joint_names=m.joint_names, fps=50.0, robot=m.robot, skeleton=sk).save(tmp_path / "b.npz")
    )
    np.testing.assert_array_equal(m2.skeleton, sk)
    assert m2.trim(0.02).skeleton.shape == (4, 20, 3) and m2.concatenate(back).skeleton is None
    with pytest.raises(ValueError, match="skeleton"):
        Motion(t=t, q=m.q, joint_names=m.joint_names, fps=50.0, robot=m.robot, skeleton=sk[:3])


@pytest.mark.slow
def test_retarget_and_record_write_bags(shared: Path, tmp_path: Path, robot: RobotModel) -> None:
    rec = shared / "data" / "msrc12" / RECORDING
    assert main(["retarget", str(rec), "-o", str(tmp_path / "r.mcap")]) == 0
    assert main(["retarget", str(rec), "-o", str(tmp_path / "r.npz")]) == 0
    motion = Motion.load(tmp_path / "r.npz")
    assert motion.skeleton is None  # kept only when asked (or in a bag)
    js = read_topic(tmp_path / "r.mcap", "/joint_states")
    np.testing.assert_array_equal(np.array([m.position for _, m in js]), motion.q)  # type: ignore[attr-defined]
    assert len(read_topic(tmp_path / "r.mcap", "/kinemimic/skeleton")) == len(motion)
    for out in ("live.npz", "live.mcap"):
        argv = ["record", "--source", f"file:{rec}", "-o", str(tmp_path / out), "--operator", "first",
                "--countdown", "2", "--duration", "1", "--keep-skeleton"]  # fmt: skip
        assert main(argv) == 0
    live = Motion.load(tmp_path / "live.npz")
    assert live.skeleton is not None and live.skeleton_state is not None
    assert live.skeleton.shape == (len(live), 20, 3) and (live.skeleton_state == 2).any()
    back = read_topic(tmp_path / "live.mcap", "/joint_states")
    assert 0 < len(back) <= 51 and len(read_topic(tmp_path / "live.mcap", "/kinemimic/skeleton")) == len(back)
