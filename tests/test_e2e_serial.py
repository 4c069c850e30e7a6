"""End to end through real pseudo-terminals: the serial sink into the virtual robot (in-process, fast), and
``kinemimic run`` into ``kinemimic virtual-robot`` as two processes for 20 s of a real MSRC-12 recording
(slow): every decoded frame is the command the run sent, a replug mid-run loses no frame after the
reconnect, and CRC-corrupted bytes injected into the stream are counted and skipped."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from kinemimic.motion import JointCommand, Motion
from kinemimic.robot import RobotModel
from kinemimic.servo import NativeProtocol, ServoMap
from kinemimic.sim.virtual_robot import VirtualRobot, load_log
from kinemimic.sinks import parse_sink

DEADLINE = 10.0  # s: bound for anything a fast test waits on
QUANTUM_RAD = np.radians(0.005) + 1e-12  # native frames carry 0.01 deg: rounding error at most half of it


@pytest.fixture(scope="module")
def robot() -> RobotModel:
    return RobotModel.load("mbot")


@pytest.fixture(scope="module")
def servo_map(robot: RobotModel) -> ServoMap:
    return ServoMap.from_profile(robot.profile["joints"])


def expected_q(servo_map: ServoMap, q: np.ndarray) -> np.ndarray:
    """What the robot decodes for commanded ``q``: the servo angle clamped to the travel, mapped back."""
    return servo_map.from_servo_angle(servo_map.clamped_servo_angle(q))


def pose(robot: RobotModel, k: int) -> np.ndarray:
    """Small moves about the standing pose (the robot stays up), different for every ``k``."""
    return robot.clip(robot.standing_q + 0.05 * np.sin(0.2 * k + np.arange(robot.n)))


def corrupt_frame(robot: RobotModel, servo_map: ServoMap) -> bytes:
    """A native frame whose CRC no longer matches (one position byte flipped), checked to decode as exactly
    one CRC error and nothing else."""
    good = NativeProtocol().encode(robot.standing_q, servo_map, seq=40000)
    bad = bytearray(good)
    bad[8] ^= 0x5A
    d = NativeProtocol().decoder(servo_map)
    frames = d.feed(bytes(bad) + good)
    assert (d.crc_errors, d.bad_frames, [f.seq for f in frames]) == (1, 0, [40000])
    return bytes(bad)


def wait_for(cond, timeout: float = DEADLINE) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.01)
    return cond()


def inject(path: Path | str, data: bytes) -> None:
    """Write ``data`` into the stream the robot reads, as line noise would: through the device itself."""
    fd = os.open(str(path), os.O_WRONLY | os.O_NOCTTY)
    try:
        os.write(fd, data)
    finally:
        os.close(fd)


# ---------------------------------------------------------------------------------------------- fast


def test_serial_sink_into_the_virtual_robot_with_noise_and_a_replug(
    robot: RobotModel, servo_map: ServoMap, tmp_path: Path
) -> None:
    link = tmp_path / "robot"
    vr = VirtualRobot(robot, "native", "pty", link_path=link, keep_log=True, grace_s=5.0)
    vr.open()
    done: dict = {}
    th = threading.Thread(target=lambda: done.setdefault("r", vr.run()), daemon=True)
    th.start()
    sink = parse_sink(f"serial:{link}?protocol=native", robot)
    bad = corrupt_frame(robot, servo_map)
    assert wait_for(lambda: sink.connected)
    sent = []
    try:
        for k in range(120):
            q = pose(robot, k)
            sent.append(q)
            sink.send(JointCommand(t=0.02 * k, q=q), None)
            if k in (20, 30, 40):
                inject(link, bad)
            if k == 60:
                vr.replug(down_s=0.1)
            time.sleep(0.01)
        assert wait_for(lambda: vr.summary()["last_seq"] == 119)
    finally:
        sink.close()
        vr.stop()
        th.join(DEADLINE)
    c = vr.counters()
    assert (c["crc_errors"], c["bad_frames"]) == (3, 0)
    log = vr.save_log(tmp_path / "decoded.npz")
    got = load_log(log)
    seq = got["seq"]
    assert got["replug_index"].tolist() and vr.replugs == 1
    r = int(got["replug_index"][0])
    assert np.all(np.diff(seq[:r]) == 1) and np.all(np.diff(seq[r:]) == 1)  # the noise lost nothing
    # commands sent while the device was away are gone, not delivered late: the stream resumes with the newest
    # pose, past every skipped one (how many were skipped depends on when the link noticed the hang-up)
    skipped = sink.report()["skipped_while_disconnected"]
    assert seq[0] == 0 and seq[-1] == 119 and seq[r] - seq[r - 1] - 1 >= skipped
    for s, q in zip(seq, got["q"], strict=True):
        np.testing.assert_allclose(q, expected_q(servo_map, sent[s]), atol=QUANTUM_RAD)
    assert sink.report()["reconnects"] == 1


def test_virtual_robot_ends_when_the_sender_hangs_up(robot: RobotModel) -> None:
    vr = VirtualRobot(robot, "native", "pty", grace_s=0.2)
    path = vr.open()
    sink = parse_sink(f"serial:{path}", robot)
    sink.send(JointCommand(t=0.0, q=robot.standing_q), None)
    assert wait_for(lambda: vr.counters()["frames"] == 1 or sink.report()["frames_written"] == 1)
    sink.close()  # the sender goes away
    result = vr.run(duration_s=DEADLINE)
    assert result.reason == "hangup"  # not "duration": it noticed
    assert result.summary["frames"] == 1 and result.summary["hangups"] >= 1 and not result.summary["fell"]


def test_virtual_robot_on_a_device_path(robot: RobotModel, servo_map: ServoMap) -> None:
    """Not its own pty: the robot opens a serial device (a pty slave here, as socat would make) by path."""
    master, slave = os.openpty()
    import tty

    tty.setraw(slave)
    path = os.ttyname(slave)
    vr = VirtualRobot(robot, "ssc32", path, grace_s=0.3)
    try:
        vr.open()
        from kinemimic.servo import Ssc32Protocol

        for k in range(5):
            os.write(master, Ssc32Protocol().encode(pose(robot, k), servo_map))
        os.write(master, b"#1P\r")  # a malformed group move
        assert wait_for(lambda: vr.counters()["frames"] == 5 and vr.counters()["bad_frames"] == 1)
        pulse = servo_map.pulse_resolution_rad()
        np.testing.assert_allclose(vr.physics.target, expected_q(servo_map, pose(robot, 4)), atol=pulse.max())
        os.close(master)  # the other end goes away
        master = -1
        result = vr.run(duration_s=DEADLINE)
        assert result.reason == "hangup" and result.summary["protocol"] == "ssc32"
    finally:
        vr.stop()
        for fd in (master, slave):
            if fd < 0:
                continue
            try:
                os.close(fd)
            except OSError:
                pass


# ---------------------------------------------------------------------------------------------- slow


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "kinemimic.cli", *args]


@pytest.mark.slow
def test_run_into_virtual_robot_through_a_pty(
    shared: Path, tmp_path: Path, robot: RobotModel, servo_map: ServoMap
) -> None:
    csv = shared / "data" / "msrc12" / "P2_1_1A_p12.csv"
    if not csv.is_file():
        pytest.skip(f"{csv} not in the shared data")
    link, port_file = tmp_path / "robot", tmp_path / "port"
    decoded, sent_file, stats_file = tmp_path / "decoded.npz", tmp_path / "sent.npz", tmp_path / "stats.json"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    vr = subprocess.Popen(
        _cli(
            "virtual-robot",
            "--port",
            "pty",
            "--link",
            str(link),
            "--port-file",
            str(port_file),
            "--log",
            str(decoded),
            "--grace",
            "2",
            "--replug-down",
            "0.5",
            "--json",
        ),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    run = None
    try:
        assert wait_for(port_file.exists, 30.0), "the virtual robot did not publish its port"
        assert port_file.read_text().strip() == str(link)
        t_launch = time.monotonic()
        run = subprocess.Popen(
            _cli(
                "run",
                "--source",
                f"file:{csv}",
                "--sink",
                f"serial:{link}?protocol=native",
                "--sink",
                f"file:{sent_file}",
                "--duration",
                "20",
                "--operator",
                "first",
                "--stats-json",
                str(stats_file),
                "--json",
            ),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )
        bad = corrupt_frame(robot, servo_map)

        def at(t: float) -> None:
            while time.monotonic() - t_launch < t:
                time.sleep(0.01)

        at(8.0)
        for _ in range(5):  # line noise: five corrupted frames among the run's frames
            inject(link, bad)
            time.sleep(0.1)
        at(13.0)
        vr.send_signal(signal.SIGUSR1)  # the robot goes away and comes back on a new pty
        run_out, run_err = run.communicate(timeout=60)
        assert run.returncode == 0, run_err
        vr_out, vr_err = vr.communicate(timeout=20)  # ends on its own: the sender hung up
        assert vr.returncode == 0, vr_err
    finally:
        for p in (run, vr):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()

    summary = json.loads(run_out)
    robot_side = json.loads(vr_out)
    stats = json.loads(stats_file.read_text())
    sent = Motion.load(sent_file)
    got = load_log(decoded)
    seq, q_got, t_got = got["seq"], got["q"], got["t"]
    n_sent = len(sent)

    # the run: 20 s then the ramp into the safe pose; the loop went on through the noise and the replug
    assert summary["reason"] == "duration" and summary["ticks"] == n_sent
    assert summary["ticks"] + summary["missed_ticks"] >= 20 * 50
    gaps = np.diff(sent.t)
    assert gaps.max() < 0.5, f"the loop stalled for {gaps.max():.3f} s"
    serial = next(s for s in stats["sinks"] if s["sink"] == "serial")
    assert serial["reconnects"] == 1 and serial["resent_on_reconnect"] == 1

    # the robot: every frame decoded is a command the run sent, within the 0.01 deg quantisation
    assert robot_side["reason"] == "hangup" and robot_side["replugs"] == 1
    assert robot_side["crc_errors"] == 5 and robot_side["bad_frames"] == 0
    assert len(seq) == robot_side["frames"] and seq.max() < n_sent
    expect = expected_q(servo_map, sent.q[seq])
    err = np.abs(q_got - expect).max()
    assert err <= QUANTUM_RAD, f"decoded angles off by {np.degrees(err):.4f} deg"

    # sequence numbers: contiguous everywhere (the noise cost nothing) but at the replug
    (r,) = got["replug_index"].tolist()
    assert np.all(np.diff(seq[:r]) == 1) and np.all(np.diff(seq[r:]) == 1)
    assert seq[0] == 0 and seq[-1] == n_sent - 1  # from the first command to the last (the safe pose)
    lost = int(seq[r] - seq[r - 1] - 1)
    assert lost == robot_side["frames_missing"] == len(sent) - len(seq)
    assert lost >= 0.5 * 50 * 0.8  # the robot was away for 0.5 s: those commands could not reach it
    # every command is accounted for: written, or dropped / skipped while the robot was away (less the one
    # skipped command the reconnect resent). One more may be lost unseen: a frame the run wrote into the pty
    # in the instant the robot hung up is gone with the closed end (seen once, on a loaded machine).
    unseen = (
        n_sent
        - len(seq)
        - (serial["frames_dropped"] + serial["skipped_while_disconnected"] - serial["resent_on_reconnect"])
    )
    assert unseen in (0, 1)
    # the first frame after the reconnect is the current pose, not one queued before the robot went away:
    # such a frame would be at least the 0.5 s outage old when it arrived
    t_cmd = sent.meta["clock_t0_s"] + sent.t  # the run's clock; perf_counter is one time base per machine
    assert t_got[r] > got["replug_t"][0]
    assert 0.0 < t_got[r] - t_cmd[seq[r]] < 0.4
    np.testing.assert_allclose(q_got[-1], expected_q(servo_map, robot.standing_q), atol=QUANTUM_RAD)

    latency_ms = (t_got - t_cmd[seq]) * 1e3
    print(
        f"\ne2e: {n_sent} commands, {len(seq)} frames decoded (max error {np.degrees(err):.4f} deg), "
        f"{lost} lost at the replug, "
        f"{robot_side['crc_errors']} CRC errors skipped; command->decoded p50/p99 "
        f"{np.percentile(latency_ms, 50):.2f}/{np.percentile(latency_ms, 99):.2f} ms; loop jitter p99 "
        f"{summary['jitter_ms']['p99']} ms, {summary['missed_ticks']} missed; "
        f"robot fell: {robot_side['fell']}"
    )
