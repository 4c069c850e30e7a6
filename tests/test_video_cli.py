"""The video path from the command line: ``retarget CLIP`` offline, and a take in which nobody leads."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from kinemimic.cli import main

pytest.importorskip("mediapipe")
cv2 = pytest.importorskip("cv2")

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def model(shared: Path) -> Path:
    p = shared / "models" / "mediapipe" / "pose_landmarker_full.task"
    if not p.is_file():
        pytest.skip("no shared pose model")
    return p


def _write(path: Path, frames: list[np.ndarray], fps: float, fourcc: str) -> bool:
    h, w = frames[0].shape[:2]
    out = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), fps, (w, h))
    if not out.isOpened():
        return False
    for f in frames:
        out.write(f)
    out.release()
    return path.is_file() and path.stat().st_size > 0


@pytest.fixture(scope="module")
def clip(shared: Path) -> list[np.ndarray]:
    """The first 1.33 s of the one-person video at a third of its size (BGR frames)."""
    p = shared / "data" / "video" / "ntu_S001C001P001R001A001_rgb.avi"
    if not p.is_file():
        pytest.skip("no shared video")
    cap = cv2.VideoCapture(str(p))
    frames = []
    while len(frames) < 40:
        ok, bgr = cap.read()
        if not ok:
            break
        frames.append(cv2.resize(bgr, (640, 360), interpolation=cv2.INTER_AREA))
    cap.release()
    return frames


@pytest.mark.parametrize("suffix, fourcc", [(".avi", "MJPG"), (".mp4", "mp4v")])
def test_retarget_a_video_file_offline_every_frame(
    clip, model: Path, tmp_path: Path, suffix: str, fourcc: str, capsys, monkeypatch: pytest.MonkeyPatch
) -> None:
    video = tmp_path / f"clip{suffix}"
    if not _write(video, clip, 30.0, fourcc):
        pytest.skip(f"OpenCV cannot write {suffix} here")
    monkeypatch.setenv("KINEMIMIC_POSE_MODEL", str(model))
    out = tmp_path / "clip.npz"
    assert main(["retarget", str(video), "-o", str(out), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["frames"] == len(clip) and s["video"]["frames"] == len(clip)  # every frame, none skipped
    assert s["video"]["pose_fps"] > 0 and s["video"]["pose_ms"]["n"] == len(clip)
    assert s["video"]["people"] == 1 and s["video"]["operator"]["changes"] == 1
    assert out.is_file()


def test_a_take_with_nobody_warns_holds_the_safe_pose_and_fails_unless_allowed(
    model: Path, tmp_path: Path, capsys, monkeypatch: pytest.MonkeyPatch
) -> None:
    video = tmp_path / "empty.avi"
    rng = np.random.default_rng(0)
    room = (rng.random((240, 320, 3)) * 60 + 100).astype(np.uint8)  # a textured wall, nobody in view
    if not _write(video, [room] * 25, 20.0, "MJPG"):
        pytest.skip("OpenCV cannot write an MJPG video here")
    monkeypatch.setenv("KINEMIMIC_POSE_MODEL", str(model))
    out = tmp_path / "take.npz"
    args = ["record", "--source", f"video:{video}?realtime=0", "-o", str(out), "--countdown", "0", "--json"]
    assert main(args) == 1
    io = capsys.readouterr()
    assert "operator: waiting" in io.err
    assert "warning: nobody was the operator" in io.err and "--allow-empty" in io.err
    assert not out.exists()
    s = json.loads(io.out)
    assert s["operator_s"] == 0 and s["operator_changes"] == 0 and not s["written"]

    assert main([*args, "--allow-empty"]) == 0
    io = capsys.readouterr()
    assert "warning: nobody was the operator" in io.err
    from kinemimic.motion import Motion
    from kinemimic.robot import RobotModel

    m = Motion.load(out)
    standing = RobotModel.load("mbot").standing_q
    np.testing.assert_allclose(m.q, np.broadcast_to(standing, m.q.shape), atol=1e-9)  # the safe pose throughout


def test_run_live_from_a_video_reports_the_pose_stage_and_camera_to_wire_latency(
    clip, model: Path, tmp_path: Path, capsys, monkeypatch: pytest.MonkeyPatch
) -> None:
    video = tmp_path / "clip.avi"
    if not _write(video, clip, 30.0, "MJPG"):
        pytest.skip("OpenCV cannot write an MJPG video here")
    monkeypatch.setenv("KINEMIMIC_POSE_MODEL", str(model))
    stats = tmp_path / "stats.json"
    args = ["run", "--source", f"video:{video}?loop=1", "--sink", "null", "--duration", "3", "--stats-json", str(stats)]
    assert main(args) == 0
    err = capsys.readouterr().err
    assert "operator: waiting" in err and "operator: person" in err
    s = json.loads(stats.read_text())
    assert s["pose_ms"]["n"] >= 2 and s["pose_ms"]["p50"] > 0
    c = s["camera_to_wire_ms"]
    assert c["capture_to_wire"]["n"] >= 1
    # the filter's delay comes on top of capture to wire
    assert c["capture_to_wire"]["p50"] > 0
    assert c["p50"] == pytest.approx(c["capture_to_wire"]["p50"] + c["filter_delay"]["arms"], abs=0.02)
    assert s["operator_s"] > 0 and s["operator_changes"] == 1
    assert s["runtime"]["source"]["capture_time"] is True
