"""Sinks: spec parsing and its errors, the serial sink's frames, reconnect and latency (FakeLink and a real
pty), the physics sink, the IMU feedback wrapper, the motion file sink, and the runtime driving them."""

from __future__ import annotations

import errno
import os
import select
import time
from pathlib import Path

import numpy as np
import pytest

from kinemimic.calibration import Calibration
from kinemimic.errors import ConfigError
from kinemimic.motion import JointCommand, Motion
from kinemimic.pipeline import ImuFeedback
from kinemimic.robot import RobotModel
from kinemimic.runtime import FakeClock, ListSink, NullSink, OperatorSettings, Runtime, RuntimeSettings
from kinemimic.servo import PROTOCOL_NAMES, FakeLink, ServoMap, make_protocol
from kinemimic.sinks import (
    FileSink,
    MotionRecorder,
    SerialSink,
    SimSink,
    parse_sink,
    sink_report,
)
from kinemimic.sources.live import ScriptedSource

DEADLINE = 5.0  # s: bound for anything a test waits on; a pass takes milliseconds


@pytest.fixture(scope="module")
def robot() -> RobotModel:
    return RobotModel.load("mbot")


def pose(robot: RobotModel, k: int) -> np.ndarray:
    """A pose inside the joint limits that differs for every ``k``."""
    w = 0.5 + 0.4 * np.sin(0.37 * k + np.arange(robot.n))
    return robot.lower_rad + w * (robot.upper_rad - robot.lower_rad)


def decode(robot: RobotModel, data: bytes, protocol: str = "native", calibration=None) -> list:
    sm = ServoMap.from_profile(robot.profile["joints"])
    return make_protocol(protocol).decoder(sm, calibration).feed(data)


def expected_q(robot: RobotModel, q: np.ndarray) -> np.ndarray:
    """What a decoder gives back for ``q``: the servo angle clamped to the travel, mapped back."""
    sm = ServoMap.from_profile(robot.profile["joints"])
    return sm.from_servo_angle(sm.clamped_servo_angle(q))


QUANTUM_RAD = np.radians(0.005) + 1e-12  # native frames carry 0.01 deg: rounding error at most half of it


# ---------------------------------------------------------------------------------------------- specs


def test_parse_each_kind(robot: RobotModel, tmp_path: Path) -> None:
    clock = FakeClock()
    null = parse_sink("null", robot, clock=clock)
    assert isinstance(null, NullSink) and null.clock is clock
    f = parse_sink(f"file:{tmp_path / 'out.npz'}", robot)
    assert isinstance(f, FileSink) and f.path == tmp_path / "out.npz"
    sim = parse_sink("sim?seed=3&imu=1&backlash=0", robot)
    try:
        assert isinstance(sim, SimSink) and sim.imu and sim.threaded
        assert np.all(sim.physics.sim.backlash_rad == 0.0)
    finally:
        sim.close()
    ser = parse_sink("serial:loop://?protocol=ssc32&baud=9600&backlog=1", robot, clock=clock)
    try:
        assert isinstance(ser, SerialSink)
        assert (ser.device, ser.protocol.name, ser.baud, ser.max_backlog) == ("loop://", "ssc32", 9600, 1)
    finally:
        ser.close()
    default = parse_sink("serial:loop://", robot)
    try:
        assert (default.protocol.name, default.baud) == ("native", 115200)
    finally:
        default.close()


@pytest.mark.parametrize(
    ("spec", "match"),
    [
        ("speaker:1", r"unknown kind 'speaker'.*serial:DEVICE.*sim.*file:OUT\.npz.*null"),
        ("", r"unknown kind ''"),
        ("serial:", r"needs a device"),
        (
            "serial:/dev/ttyX?protocol=pwm",
            r"unknown protocol 'pwm'; choose one of native, ssc32, maestro, "
            r"dynamixel",
        ),
        ("serial:/dev/ttyX?baud=fast", r"baud='fast' is not an integer"),
        ("serial:/dev/ttyX?baud=0", r"baud='0' must be >= 1"),
        (
            "serial:/dev/ttyX?parity=N",
            r"unknown option 'parity' for serial \(known: protocol, baud, "
            r"backlog\)",
        ),
        ("serial:/dev/ttyX?backlog=-1", r"backlog='-1' must be >= 0"),
        ("serial:/dev/ttyX?protocol", r"options must be written \?key=value"),
        ("file:", r"needs an output path"),
        ("file:out.csv", r"must end in \.npz"),
        ("sim:robot2", r"sim takes no target"),
        ("sim?imu=maybe", r"imu='maybe' must be 0 or 1"),
        ("sim?seed=-1", r"seed='-1' must be >= 0"),
        ("null?x=1", r"unknown option 'x' for null \(known: none\)"),
    ],
)
def test_bad_specs_are_one_line_config_errors(robot: RobotModel, spec: str, match: str) -> None:
    with pytest.raises(ConfigError, match=match) as info:
        parse_sink(spec, robot)
    assert "\n" not in str(info.value)
    assert repr(spec) in str(info.value)


def test_unknown_protocol_lists_every_valid_one(robot: RobotModel) -> None:
    with pytest.raises(ConfigError) as info:
        parse_sink("serial:COM5?protocol=x", robot)
    assert all(name in str(info.value) for name in PROTOCOL_NAMES)


def test_file_sink_spec_naming_a_directory_is_an_error(robot: RobotModel, tmp_path: Path) -> None:
    d = tmp_path / "dir.npz"
    d.mkdir()
    with pytest.raises(ConfigError, match="is a directory"):
        parse_sink(f"file:{d}", robot)


# ---------------------------------------------------------------------------------------------- serial


def fake_serial(
    robot: RobotModel, protocol: str = "native", calibration=None, clock=None
) -> tuple[SerialSink, FakeLink]:
    clock = clock or FakeClock()
    link = FakeLink(clock=clock.now)
    return SerialSink("fake", robot, protocol, calibration=calibration, clock=clock, link=link), link


@pytest.mark.parametrize("protocol", PROTOCOL_NAMES)
def test_serial_frames_are_the_protocol_encoding_of_each_command(robot: RobotModel, protocol: str) -> None:
    sink, link = fake_serial(robot, protocol)
    sm = ServoMap.from_profile(robot.profile["joints"])
    proto = make_protocol(protocol)
    for k in range(5):
        sink.send(JointCommand(t=0.02 * k, q=pose(robot, k)), None)
    assert link.frames == [proto.encode(pose(robot, k), sm, seq=k) for k in range(5)]


def test_serial_sink_applies_the_calibration(robot: RobotModel) -> None:
    cal = Calibration.from_degrees({"l_knee": 2.5, "r_shoulder_roll": -4.0}, robot="mbot")
    sink, link = fake_serial(robot, calibration=cal)
    q = robot.standing_q
    sink.send(JointCommand(t=0.0, q=q), None)
    (plain,) = decode(robot, link.data)  # an ideal robot reads the calibrated angles
    c = cal.as_array(robot.joint_names)
    np.testing.assert_allclose(plain.q_rad, expected_q(robot, q + c), atol=QUANTUM_RAD)
    (same,) = decode(robot, link.data, calibration=c)  # the physical robot, whose horns sit off by c
    np.testing.assert_allclose(same.q_rad, expected_q(robot, q + c) - c, atol=QUANTUM_RAD)


def test_serial_latency_is_arrival_to_bytes_written(robot: RobotModel) -> None:
    clock = FakeClock(10.0)
    sink, link = fake_serial(robot, clock=clock)
    sink.send(JointCommand(t=10.0, q=robot.standing_q), 9.97)  # a skeleton that arrived 30 ms ago
    sink.send(JointCommand(t=10.0, q=robot.standing_q), None)  # a hold: no latency sample
    assert sink.write_log.writes == 2
    assert sink.write_log.latencies() == pytest.approx([0.03])


def test_serial_reconnect_sends_the_current_pose_first_then_continues(robot: RobotModel) -> None:
    sink, link = fake_serial(robot)
    for k in range(3):
        sink.send(JointCommand(t=0.02 * k, q=pose(robot, k)), None)
    link.disconnect()
    for k in range(3, 8):  # the robot is away: nothing queues up, the loop never waits
        sink.send(JointCommand(t=0.02 * k, q=pose(robot, k)), None)
    assert sink.skipped == 5
    link.reconnect()
    sink.send(JointCommand(t=0.16, q=pose(robot, 8)), None)
    frames = decode(robot, link.data)
    assert [f.seq for f in frames] == [0, 1, 2, 7, 8]  # contiguous after the reconnect point
    np.testing.assert_allclose(frames[3].q_rad, expected_q(robot, pose(robot, 7)), atol=QUANTUM_RAD)
    rep = sink.report()
    assert (rep["resent_on_reconnect"], rep["skipped_while_disconnected"], rep["reconnects"]) == (1, 5, 1)


class ManualLink(FakeLink):
    """A link whose writes complete when the test says so (:meth:`complete`), like a busy writer thread; one
    frame slot, newest wins, as :class:`SerialLink` with ``queue_size=1``."""

    def __init__(self, clock) -> None:
        super().__init__(clock=clock)
        self.slot: bytes | None = None

    def send(self, frame: bytes) -> None:
        if not self._connected:
            return super().send(frame)
        if self.slot is not None:
            self._stats = self._stats.__class__(
                **{**self._stats.__dict__, "frames_dropped": self._stats.frames_dropped + 1}
            )
        self.slot = bytes(frame)

    def complete(self) -> None:
        frame, self.slot = self.slot, None
        if frame is not None:
            self._deliver(frame)

    def disconnect(self, reason: str = "gone") -> None:
        """As SerialLink: the frame whose write failed is kept in the slot for after the reconnect."""
        if self.slot is not None:
            self._pending.append(self.slot)
            self.slot = None
        super().disconnect(reason)


def test_serial_backlog_absorbs_a_burst_and_keeps_the_newest(robot: RobotModel) -> None:
    clock = FakeClock()
    link = ManualLink(clock.now)
    sink = SerialSink("manual", robot, clock=clock, link=link, max_backlog=4)
    for k in range(4):  # a late tick's catch-up burst while the writer is busy with frame 0
        sink.send(JointCommand(t=0.02 * k, q=pose(robot, k)), None)
    for _ in range(4):
        link.complete()
    assert [f.seq for f in decode(robot, link.data)] == [0, 1, 2, 3]  # nothing lost
    for k in range(4, 14):  # a link far slower than the loop: the newest poses win
        sink.send(JointCommand(t=0.02 * k, q=pose(robot, k)), None)
    for _ in range(6):
        link.complete()
    assert [f.seq for f in decode(robot, link.data)][4:] == [4, 10, 11, 12, 13]
    assert sink.backlog_dropped == 5 and sink.dropped == 5 and link.stats().frames_dropped == 0


def test_serial_reconnect_discards_the_backlog(robot: RobotModel) -> None:
    clock = FakeClock()
    link = ManualLink(clock.now)
    sink = SerialSink("manual", robot, clock=clock, link=link)
    for k in range(3):  # frame 0 is in the link, 1 and 2 wait ...
        sink.send(JointCommand(t=0.02 * k, q=pose(robot, k)), None)
    link.disconnect()  # ... when the device goes away
    for k in range(3, 6):
        sink.send(JointCommand(t=0.02 * k, q=pose(robot, k)), None)
    link.reconnect()  # the current pose replaces the stale frame the link kept
    link.complete()
    sink.send(JointCommand(t=0.12, q=pose(robot, 6)), None)
    link.complete()
    assert [f.seq for f in decode(robot, link.data)] == [5, 6]
    assert sink.skipped == 3 and sink.resent == 1


class Pty:
    """A pty pair; the sink opens ``path`` (the slave), the test reads ``master``."""

    def __init__(self) -> None:
        self.master, self._slave = os.openpty()
        self.path = os.ttyname(self._slave)
        self.data = bytearray()

    def read_for(self, seconds: float) -> bytes:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            r, _, _ = select.select([self.master], [], [], 0.01)
            if r:
                try:
                    self.data += os.read(self.master, 1 << 16)
                except OSError as exc:
                    if exc.errno != errno.EIO:
                        raise
        return bytes(self.data)

    def close(self) -> None:
        for fd in (self.master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass


def test_serial_sink_over_a_real_pty(robot: RobotModel) -> None:
    pty = Pty()
    sink = parse_sink(f"serial:{pty.path}?protocol=native", robot)
    try:
        for k in range(10):
            sink.send(JointCommand(t=0.02 * k, q=pose(robot, k)), time.perf_counter())
            pty.read_for(0.005)
        deadline = time.monotonic() + DEADLINE
        while len(decode(robot, bytes(pty.data))) < 10 and time.monotonic() < deadline:
            pty.read_for(0.01)
        frames = decode(robot, bytes(pty.data))
        assert [f.seq for f in frames] == list(range(10))
        for k, f in enumerate(frames):
            np.testing.assert_allclose(f.q_rad, expected_q(robot, pose(robot, k)), atol=QUANTUM_RAD)
        assert sink.write_log.writes == 10 and len(sink.write_log.latencies()) == 10
    finally:
        sink.close()
        pty.close()


def test_serial_sink_never_blocks_without_a_device(robot: RobotModel, tmp_path: Path) -> None:
    sink = parse_sink(f"serial:{tmp_path / 'rfcomm9'}", robot)
    try:
        assert not sink.connected
        for k in range(50):  # accepted and counted; nothing waits for the device
            sink.send(JointCommand(t=0.02 * k, q=pose(robot, k)), None)
        assert sink.skipped == 50 and sink.dropped >= 50 and not sink._backlog
        assert "rfcomm9" in (sink.report()["last_error"] or "")
    finally:
        sink.close()


# ---------------------------------------------------------------------------------------------- physics


def test_sim_sink_stands_on_the_standing_pose_and_falls_on_a_bad_one(robot: RobotModel) -> None:
    stand = SimSink(robot, threaded=False)
    for k in range(100):
        stand.send(JointCommand(t=0.02 * k, q=robot.standing_q), None)
    r = stand.report()
    assert (r["fell"], r["steps"], r["commands"]) == (False, 100, 100)
    assert r["sim_time_s"] == pytest.approx(2.0)

    q = np.array(robot.standing_q)
    q[robot.joint_names.index("r_hip_roll")] = 1.0  # a leg flung sideways
    fall = SimSink(robot, threaded=False)
    for k in range(100):
        fall.send(JointCommand(t=0.02 * k, q=q), None)
    r = fall.report()
    assert r["fell"] and 0.0 < r["fall_time_s"] <= 2.0 and r["max_tilt_deg"] > 45.0
    assert fall.fell


def test_sim_sink_thread_steps_live(robot: RobotModel) -> None:
    sink = SimSink(robot, rate_hz=50.0)
    try:
        sink.send(JointCommand(t=0.0, q=robot.standing_q), None)
        deadline = time.monotonic() + DEADLINE
        while sink.physics.steps < 5 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert sink.physics.steps >= 5
    finally:
        sink.close()
    steps = sink.physics.steps
    time.sleep(0.05)
    assert sink.physics.steps == steps  # closed: the thread is gone
    roll, pitch = sink.imu_rp()
    assert abs(roll) < 0.1 and abs(pitch) < 0.1  # standing upright


def test_sim_sink_has_its_own_model(robot: RobotModel) -> None:
    sink = SimSink(robot, threaded=False)
    assert sink.physics.robot is not robot and sink.physics.robot.model is not robot.model


def test_sim_imu_feeds_the_real_pipeline_through_the_runtime(robot: RobotModel, shared: Path) -> None:
    from kinemimic.pipeline import Pipeline
    from kinemimic.sources import load

    seq = load(shared / "data" / "msrc12" / "P2_1_1A_p12.csv")
    clock = FakeClock()
    frames = [(i / 30.0, [s]) for i, s in enumerate(list(seq)[:90])]
    sim = SimSink(robot, threaded=False, imu=True)
    pipeline = Pipeline(robot)
    seen: list = []
    step = pipeline.step

    def spy(skeleton, imu_rp=None):
        seen.append(imu_rp)
        return step(skeleton, imu_rp=imu_rp)

    pipeline.step = spy  # type: ignore[method-assign]
    keep = ListSink(clock)
    rt = Runtime(
        ImuFeedback(pipeline, sim.measured_up, sim.measured_gyro),
        ScriptedSource(frames, clock),
        [sim, keep],
        clock=clock,
        settings=RuntimeSettings(operator=OperatorSettings(policy="first")),
    )
    result = rt.run(duration_s=3.0)
    assert result.reason in ("duration", "source_ended")
    assert seen and all(isinstance(r, tuple) and len(r) == 2 for r in seen)
    assert any(r != (0.0, 0.0) for r in seen)  # the robot's measured lean reached the balance stage
    assert not sim.report()["fell"]
    np.testing.assert_allclose(keep.q[-1], robot.standing_q, atol=1e-9)  # ended in the safe pose


# ---------------------------------------------------------------------------------------------- files


def test_file_sink_writes_the_commands_as_a_motion_atomically_on_close(robot: RobotModel, tmp_path: Path) -> None:
    out = tmp_path / "run.npz"
    sink = parse_sink(f"file:{out}", robot)
    sink.mode, sink.source = "mirror", "file:rec.csv"
    for k in range(20):
        cmd = JointCommand(t=100.0 + 0.02 * k, q=pose(robot, k), stability=k % 3, com=[0.0, 0.01 * k, 0.2])
        sink.send(cmd, None)
        assert not out.exists()  # nothing is written before the end
    sink.close()
    m = Motion.load(out)
    assert len(m) == 20 and m.fps == 50.0 and m.robot == "mbot" and m.mode == "mirror"
    np.testing.assert_allclose(m.t, 0.02 * np.arange(20), atol=1e-9)
    np.testing.assert_allclose(m.q, np.array([pose(robot, k) for k in range(20)]))
    np.testing.assert_array_equal(m.stability, np.arange(20) % 3)
    assert m.meta["clock_t0_s"] == pytest.approx(100.0) and m.source == "file:rec.csv"
    assert [p.name for p in tmp_path.iterdir()] == ["run.npz"]  # no temporary file left behind
    assert sink_report(sink)["written"]


def test_file_sink_without_commands_writes_nothing(robot: RobotModel, tmp_path: Path) -> None:
    sink = FileSink(tmp_path / "none.npz", robot)
    sink.close()
    assert not (tmp_path / "none.npz").exists() and not sink.report()["written"]


def test_motion_recorder_keeps_only_what_it_is_told_to(robot: RobotModel) -> None:
    rec = MotionRecorder(robot, recording=False)
    rec.send(JointCommand(t=0.0, q=pose(robot, 0)), None)
    rec.start()
    rec.send(JointCommand(t=0.02, q=pose(robot, 1)), None)
    rec.send(JointCommand(t=0.02, q=pose(robot, 2)), None)  # time must increase: ignored
    rec.send(JointCommand(t=0.04, q=pose(robot, 3)), None)
    rec.stop()
    rec.send(JointCommand(t=0.06, q=pose(robot, 4)), None)
    m = rec.motion()
    assert m is not None and len(m) == 2
    np.testing.assert_allclose(m.q, [pose(robot, 1), pose(robot, 3)])
    assert MotionRecorder(robot).motion() is None
