"""Interactive programming: ``record`` (countdown, gate, keys) and ``play`` (the 50 Hz player) on a fake
clock, the round trip record -> file -> play, and the commands' CLI errors."""

from __future__ import annotations

import io
import queue
import sys
import types
from pathlib import Path

import numpy as np
import pytest

from kinemimic.cli import main
from kinemimic.commands.record import RecordingGate, RecordKeys
from kinemimic.motion import JointCommand, Motion
from kinemimic.robot import RobotModel
from kinemimic.runtime import FakeClock, ListSink, OperatorSettings, Runtime, RuntimeSettings
from kinemimic.runtime.player import MotionPlayer
from kinemimic.sinks import MotionRecorder
from kinemimic.sources.live import ScriptedSource

P = 0.02


@pytest.fixture(scope="module")
def robot() -> RobotModel:
    return RobotModel.load("mbot")


@pytest.fixture(scope="module")
def recording(shared: Path):
    from kinemimic.sources import load

    return load(shared / "data" / "msrc12" / "P2_1_1A_p12.csv")


def scripted(recording, clock: FakeClock, seconds: float) -> ScriptedSource:
    """The recording's frames at its own 30 Hz, as they would arrive live."""
    n = int(seconds * 30)
    return ScriptedSource([(i / 30.0, [s]) for i, s in enumerate(list(recording)[:n])], clock)


def record(
    robot: RobotModel,
    recording,
    clock: FakeClock,
    *,
    countdown_s: float,
    duration_s: float | None,
    source_s: float = 10.0,
    extra: list | None = None,
):
    from kinemimic.pipeline import Pipeline

    rec = MotionRecorder(robot)
    events: list = []
    rt = Runtime(
        Pipeline(robot),
        scripted(recording, clock, source_s),
        [],
        clock=clock,
        settings=RuntimeSettings(operator=OperatorSettings(policy="first")),
    )
    gate = RecordingGate(
        rec,
        countdown_s,
        duration_s,
        on_done=rt.stop,
        on_event=lambda k, v: events.append((k, v)),
        ending=lambda: rt.status()["ending"] is not None,
    )
    live = ListSink(clock)
    rt.sinks = [gate, live, *(extra or [])]
    result = rt.run()
    return rec.motion(), events, result, live, gate


# ---------------------------------------------------------------------------------------------- record


def test_countdown_then_exactly_the_recording_time(robot: RobotModel, recording) -> None:
    clock = FakeClock()
    motion, events, result, live, _ = record(robot, recording, clock, countdown_s=1.0, duration_s=2.0)
    assert events == [("countdown", 1), ("recording", 2.0), ("stopped", 100)]
    assert motion is not None and len(motion) == 100 and motion.fps == 50.0
    np.testing.assert_allclose(motion.t, P * np.arange(100), atol=1e-9)
    # the motion is what the robot was sent during the recording window, starting 1 s in
    t_live = live.t - live.t[0]
    i0 = int(np.argmin(np.abs(t_live - 1.0)))
    np.testing.assert_allclose(motion.q, live.q[i0 : i0 + 100])
    assert result.reason == "stop"  # the gate ended the run ...
    np.testing.assert_allclose(live.q[-1], robot.standing_q, atol=1e-9)  # ... in the safe pose


def test_a_key_stops_the_recording(robot: RobotModel, recording) -> None:
    clock = FakeClock()
    holder: dict = {}

    class StopAt:  # presses the key 1.5 s into the run
        def send(self, cmd, t_arrival):
            if cmd.t >= 1.5 and "gate" in holder:
                holder["gate"].request_stop()

        def close(self):
            pass

    rec = MotionRecorder(robot)
    from kinemimic.pipeline import Pipeline

    rt = Runtime(
        Pipeline(robot),
        scripted(recording, clock, 10.0),
        [],
        clock=clock,
        settings=RuntimeSettings(operator=OperatorSettings(policy="first")),
    )
    gate = RecordingGate(rec, 0.5, None, on_done=rt.stop)
    holder["gate"] = gate
    rt.sinks = [StopAt(), gate]
    rt.run()
    motion = rec.motion()
    assert motion is not None and len(motion) == 50  # 0.5 s to 1.5 s


def test_the_end_of_the_run_ends_the_recording_before_the_safe_ramp(robot: RobotModel, recording) -> None:
    clock = FakeClock()
    motion, events, result, live, gate = record(robot, recording, clock, countdown_s=0.0, duration_s=None, source_s=2.0)
    assert result.reason == "source_ended" and gate.state == "done"
    assert motion is not None
    # the ramp into the safe pose (after the source's end) is not part of the program
    assert motion.duration_s < live.t[-1] - live.t[0] - 1.0
    assert events[-1] == ("stopped", len(motion))


def test_record_keys_enter_and_s_stop_other_keys_are_commands() -> None:
    stops: list[int] = []
    q: queue.Queue[str] = queue.Queue()
    keys = RecordKeys(q, io.StringIO("m\n\ns\nn\n"))
    keys.on_stop = lambda: stops.append(1)
    keys.start()
    keys.close()
    keys._thread.join(2.0)  # type: ignore[union-attr]
    assert len(stops) == 2  # the empty line (Enter) and s
    got = []
    while not q.empty():
        got.append(q.get_nowait())
    assert got == ["mirror_mode", "switch_operator"]


def test_gate_validates_its_times(robot: RobotModel) -> None:
    from kinemimic.errors import ConfigError

    with pytest.raises(ConfigError, match="--countdown"):
        RecordingGate(MotionRecorder(robot), -1.0)
    with pytest.raises(ConfigError, match="--duration"):
        RecordingGate(MotionRecorder(robot), 1.0, 0.0)


# ---------------------------------------------------------------------------------------------- play


def play(motion: Motion, robot: RobotModel, **kw) -> tuple[ListSink, object, MotionPlayer]:
    clock = FakeClock(50.0)
    out = ListSink(clock)
    duration = kw.pop("duration_s", None)
    player = MotionPlayer(motion, robot, [out], clock=clock, **kw)
    result = player.run(duration)
    return out, result, player


def synthetic_motion(robot: RobotModel, seconds: float = 1.0, fps: float = 50.0) -> Motion:
    t = np.arange(int(seconds * fps) + 1) / fps
    w = 0.5 + 0.1 * np.sin(2 * np.pi * t)[:, None] * np.cos(np.arange(robot.n))[None, :]
    q = robot.standing_q + w * 0.3 - 0.15
    return Motion(t=t, q=robot.clip(q), joint_names=robot.joint_names, fps=fps, robot=robot.name)


def played(out: ListSink) -> np.ndarray:
    return np.array([c.q for c in out.commands if not c.held])


def test_record_then_play_round_trip(robot: RobotModel, recording, tmp_path: Path) -> None:
    motion, *_ = record(robot, recording, FakeClock(), countdown_s=0.5, duration_s=3.0)
    assert motion is not None
    path = motion.save(tmp_path / "prog.npz")
    loaded = Motion.load(path)
    out, result, _ = play(loaded, robot)
    assert result.reason == "end" and result.missed == 0
    # the played frames are the recorded motion resampled at 50 Hz: here, the recorded frames themselves
    np.testing.assert_allclose(played(out), loaded.q, atol=1e-9)
    # from the standing pose and back to it, within the velocity limits at every tick
    np.testing.assert_allclose(out.q[0], robot.standing_q, atol=1e-9)
    np.testing.assert_allclose(out.q[-1], robot.standing_q, atol=1e-9)
    v = np.abs(np.diff(out.q, axis=0)) / P
    assert np.all(v <= robot.max_velocity_rad_s * (1 + 1e-9))
    assert np.all(np.diff(out.t) == pytest.approx(P))  # a tick every 20 ms, none skipped


def test_play_faster(robot: RobotModel) -> None:
    m = synthetic_motion(robot, 1.0)
    out, result, _ = play(m, robot, speed=2.0)
    expect = np.array([m.sample(2 * P * k) for k in range(26)])  # 0 .. 1.0 s of motion in 0.5 s
    np.testing.assert_allclose(played(out), expect, atol=1e-9)
    assert result.frames == 26


def test_play_loops_until_the_duration(robot: RobotModel) -> None:
    m = synthetic_motion(robot, 0.5)
    out, result, _ = play(m, robot, loop=True, duration_s=4.0)
    assert result.reason == "duration" and result.loops >= 2
    frames = played(out)
    period = 26  # 0.5 s of motion plus the 20 ms that join its end to its start
    np.testing.assert_allclose(frames[period : 2 * period], frames[:period], atol=1e-9)
    np.testing.assert_allclose(out.q[-1], robot.standing_q, atol=1e-9)


def test_play_clamps_to_the_joint_limits(robot: RobotModel) -> None:
    m = synthetic_motion(robot, 0.5)
    wild = Motion(t=m.t, q=m.q + 10.0, joint_names=m.joint_names, fps=m.fps, robot=m.robot)
    out, _, _ = play(wild, robot)
    assert np.all(out.q <= robot.upper_rad + 1e-12) and np.all(out.q >= robot.lower_rad - 1e-12)


def test_off_command_and_ctrl_c_end_in_the_safe_pose(robot: RobotModel) -> None:
    m = synthetic_motion(robot, 2.0)
    commands: queue.Queue[str] = queue.Queue()

    class OffAt:
        def send(self, cmd, t_arrival):
            if cmd.t >= 52.5:
                commands.put("off")

        def close(self):
            pass

    clock = FakeClock(50.0)
    out = ListSink(clock)
    res = MotionPlayer(m, robot, [OffAt(), out], clock=clock, commands=commands).run()
    assert res.reason == "stop" and res.frames < len(m)
    np.testing.assert_allclose(out.q[-1], robot.standing_q, atol=1e-9)

    class CtrlCAt:
        fired = False

        def send(self, cmd, t_arrival):
            if cmd.t >= 52.5 and not self.fired:
                self.fired = True
                raise KeyboardInterrupt

        def close(self):
            pass

    clock = FakeClock(50.0)
    out = ListSink(clock)
    res = MotionPlayer(m, robot, [out, CtrlCAt()], clock=clock).run()
    assert res.reason == "interrupted" and out.closed
    np.testing.assert_allclose(out.q[-1], robot.standing_q, atol=1e-9)


def test_player_rejects_another_robots_motion(robot: RobotModel) -> None:
    from kinemimic.errors import ConfigError

    m = Motion(t=[0.0, 0.02], q=np.zeros((2, 3)), joint_names=("a", "b", "c"), fps=50.0, robot="other")
    with pytest.raises(ConfigError, match="joints of 'other'"):
        MotionPlayer(m, robot, [])


# ---------------------------------------------------------------------------------------------- CLI


def one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert err and "\n" not in err and "Traceback" not in err
    return err


def test_cli_errors_are_one_line(capsys, tmp_path: Path) -> None:
    assert main(["play", str(tmp_path / "missing.npz"), "--sink", "null"]) == 2
    assert "no such file" in one_line_error(capsys)
    m = synthetic_motion(RobotModel.load("mbot"), 0.1).save(tmp_path / "m.npz")
    assert main(["play", str(m), "--sink", "serial:COM1?protocol=morse"]) == 2
    assert "choose one of native, ssc32, maestro, dynamixel" in one_line_error(capsys)
    assert main(["play", str(m), "--sink", "null", "--speed", "0"]) == 2
    assert "--speed" in one_line_error(capsys)
    assert main(["record", "--source", "file:x.csv", "-o", str(tmp_path / "out.txt")]) == 2
    assert "must end in .npz" in one_line_error(capsys)
    assert main(["virtual-robot", "--port", str(tmp_path / "ttyNONE")]) == 1
    assert "cannot open serial device" in one_line_error(capsys)
    assert main(["virtual-robot", "--port", "/dev/ttyS0", "--link", str(tmp_path / "l")]) == 2
    assert "--link" in one_line_error(capsys)


def test_run_sink_and_voice_errors_are_one_line(capsys, shared: Path, monkeypatch) -> None:
    csv = shared / "data" / "msrc12" / "P2_1_1A_p12.csv"
    assert main(["run", "--source", f"file:{csv}", "--sink", "printer:1"]) == 2
    assert "unknown kind 'printer'" in one_line_error(capsys)

    monkeypatch.setitem(sys.modules, "kinemimic.voice", None)  # a build without voice commands
    assert main(["run", "--source", f"file:{csv}", "--sink", "null", "--voice"]) == 2
    assert "--voice" in one_line_error(capsys)

    class NoMicrophone:
        def __init__(self, commands, *a, **kw):
            raise OSError("Error querying device -1\nmore detail")

    fake = types.ModuleType("kinemimic.voice")
    fake.VoiceListener = NoMicrophone  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "kinemimic.voice", fake)
    assert main(["run", "--source", f"file:{csv}", "--sink", "null", "--voice"]) == 2
    assert "cannot listen: OSError: Error querying device -1" in one_line_error(capsys)


@pytest.mark.slow
def test_cli_record_then_play_short_real_durations(shared: Path, tmp_path: Path, capsys) -> None:
    import json

    csv = shared / "data" / "msrc12" / "P2_1_1A_p12.csv"
    out = tmp_path / "prog.npz"
    assert (
        main(
            [
                "record",
                "--source",
                f"file:{csv}",
                "-o",
                str(out),
                "--duration",
                "1",
                "--countdown",
                "0.5",
                "--operator",
                "first",
                "--json",
            ]
        )
        == 0
    )
    rec = json.loads(capsys.readouterr().out)
    motion = Motion.load(out)
    assert rec["frames"] == len(motion) and 1 <= len(motion) <= 51  # 1 s at 50 Hz, less any missed tick
    played_file = tmp_path / "played.npz"
    assert main(["play", str(out), "--sink", f"file:{played_file}", "--ramp", "0.2", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["reason"] == "end" and summary["frames"] >= 1
    back = Motion.load(played_file)
    np.testing.assert_allclose(back.q[0], RobotModel.load("mbot").standing_q, atol=1e-9)
    np.testing.assert_allclose(back.q[-1], RobotModel.load("mbot").standing_q, atol=1e-9)


def test_record_countdown_announcements(robot: RobotModel) -> None:
    rec = MotionRecorder(robot)
    events: list = []
    gate = RecordingGate(rec, 2.5, 0.1, on_event=lambda k, v: events.append((k, v)))
    for k in range(200):
        gate.send(JointCommand(t=k * P, q=robot.standing_q), None)
    assert events == [
        ("countdown", 3),
        ("countdown", 2),
        ("countdown", 1),
        ("recording", 0.1),
        ("stopped", 5),
    ]
