"""MediaPipe pose → Kinect skeletons: the geometry on synthetic landmarks, then the real model on bus.jpg
(IMAGE mode) and on a short video made from it (VIDEO mode, through the live source thread).

The model is the shared ``models/mediapipe/pose_landmarker_full.task``; nothing is ever downloaded (the
download path is exercised with a ``file://`` URL).
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from kinemimic.errors import ConfigError, KinemimicError, MissingExtraError
from kinemimic.skeleton import NOT_TRACKED, TRACKED, Joint
from kinemimic.sources import camera
from kinemimic.sources.camera import (
    ENV_MODEL,
    BodyTracker,
    blazepose_to_kinect,
    download_model,
    estimate_translation,
    resolve_model,
)

J = Joint
W, H = 640, 480


def _standing_world() -> np.ndarray:
    """33 BlazePose world landmarks (m) of a person facing the camera: MediaPipe axes (x to the image right,
    y down, z away), origin between the hips. The person's left is on the image's right: +x."""
    w = np.zeros((33, 3))

    def lr(i_left, i_right, x, y, z=0.0):
        w[i_left] = [x, y, z]
        w[i_right] = [-x, y, z]

    w[0] = [0.0, -0.62, -0.08]  # nose, toward the camera
    for i in range(1, 7):
        w[i] = [0.03 * (1 if i < 4 else -1), -0.66, -0.06]
    lr(7, 8, 0.07, -0.64, 0.0)  # ears
    lr(9, 10, 0.02, -0.58, -0.07)
    lr(11, 12, 0.18, -0.48)  # shoulders
    lr(13, 14, 0.22, -0.22)
    lr(15, 16, 0.24, 0.02)
    lr(17, 18, 0.25, 0.10)
    lr(19, 20, 0.23, 0.11)
    lr(21, 22, 0.22, 0.08)
    lr(23, 24, 0.10, 0.0)  # hips
    lr(25, 26, 0.11, 0.42)
    lr(27, 28, 0.11, 0.82)
    lr(29, 30, 0.11, 0.88, 0.05)
    lr(31, 32, 0.12, 0.88, -0.12)
    return w


def _project(world: np.ndarray, T: np.ndarray, fov_deg: float) -> np.ndarray:
    f = 0.5 * W / math.tan(math.radians(fov_deg) / 2)
    c = world + T
    u = f * c[:, 0] / c[:, 2] + W / 2
    v = f * c[:, 1] / c[:, 2] + H / 2
    return np.stack([u / W, v / H], axis=1)


# ------------------------------------------------------------------------------------------------------------
# Geometry.


@settings(max_examples=60, deadline=None)
@given(
    T=st.tuples(st.floats(-1.5, 1.5), st.floats(-1.0, 1.0), st.floats(1.0, 6.0)),
    noise=arrays(np.float64, (33, 3), elements=st.floats(-0.05, 0.05)),
)
def test_translation_is_recovered_from_a_pinhole_projection(T, noise) -> None:
    world = _standing_world() + noise
    T = np.array(T)
    img = _project(world, T, 60.0) * np.array([W, H])
    f = 0.5 * W / math.tan(math.radians(30.0))
    est = estimate_translation(world, img, np.ones(33), f, (W / 2, H / 2))
    np.testing.assert_allclose(est, T, atol=1e-6)


def test_translation_falls_back_when_too_few_landmarks_are_visible() -> None:
    world = _standing_world()
    img = _project(world, np.array([0.0, 0.0, 3.0]), 60.0) * np.array([W, H])
    w = np.zeros(33)
    w[:2] = 1.0
    est = estimate_translation(world, img, w, 500.0, (W / 2, H / 2), default_depth_m=2.5)
    assert est[2] == 2.5 and np.all(np.isfinite(est))


def test_blazepose_maps_to_the_kinect_camera_frame() -> None:
    world = _standing_world()
    T = np.array([0.4, -0.1, 3.0])
    vis = np.full(33, 0.9)
    vis[31] = 0.3  # left toe: inferred, so the left foot is inferred
    vis[32] = vis[30] = 0.1  # right heel and toe: not tracked
    p, s = blazepose_to_kinect(world, _project(world, T, 60.0), vis, W, H, fov_deg=60.0)
    kin = (world + T) * np.array([-1.0, -1.0, 1.0])  # the Kinect frame: x and y flipped
    np.testing.assert_allclose(p[J.SHOULDER_LEFT], kin[11], atol=1e-6)
    np.testing.assert_allclose(p[J.WRIST_RIGHT], kin[16], atol=1e-6)
    np.testing.assert_allclose(p[J.HAND_LEFT], (kin[17] + kin[19]) / 2, atol=1e-6)
    np.testing.assert_allclose(p[J.HEAD], (kin[7] + kin[8]) / 2, atol=1e-6)
    # Conventions of skeleton.py: the person's left shoulder has the smaller x, y is up, z away from the
    # sensor.
    assert p[J.SHOULDER_LEFT, 0] < p[J.SHOULDER_RIGHT, 0]
    assert p[J.HEAD, 1] > p[J.SHOULDER_CENTER, 1] > p[J.SPINE, 1] > p[J.HIP_CENTER, 1] > p[J.KNEE_LEFT, 1]
    assert p[J.HIP_CENTER, 2] == pytest.approx(3.0, abs=0.01)
    assert p[J.HIP_CENTER, 0] == pytest.approx(-0.4, abs=0.01)  # right of the image centre: negative x
    # The torso joints lie on the spine line, in order.
    hips = (p[J.HIP_LEFT] + p[J.HIP_RIGHT]) / 2
    sh = (p[J.SHOULDER_LEFT] + p[J.SHOULDER_RIGHT]) / 2
    for j in (J.HIP_CENTER, J.SPINE, J.SHOULDER_CENTER):
        d = p[j] - hips
        assert np.linalg.norm(np.cross(d, sh - hips)) < 1e-9
    assert s[J.FOOT_LEFT] == 1 and s[J.FOOT_RIGHT] == NOT_TRACKED and s[J.HEAD] == TRACKED
    # Right-handed and facing the sensor: the person's forward, left x up, points toward the sensor (-z).
    left = p[J.SHOULDER_LEFT] - p[J.SHOULDER_RIGHT]
    up = p[J.SHOULDER_CENTER] - p[J.HIP_CENTER]
    assert np.cross(left, up)[2] < 0


def test_body_tracker_keeps_ids_by_proximity() -> None:
    tr = BodyTracker()
    a, b = np.array([0.0, 0.0, 2.5]), np.array([1.2, 0.0, 2.5])
    assert tr.assign([a, b], 0.0) == [1, 2]
    assert tr.assign([b + 0.05, a - 0.05], 0.1) == [2, 1]  # order of detections does not matter
    assert tr.assign([a + [3.0, 0, 0]], 0.2) == [3]  # far from everyone: a new person
    assert tr.assign([b], 5.0) == [4]  # forgotten after max_age_s


# ------------------------------------------------------------------------------------------------------------
# The model file.


def test_model_resolution_order(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    opt = tmp_path / "opt.task"
    env = tmp_path / "env.task"
    cache = tmp_path / "cache"
    cached = cache / "models" / "pose_landmarker_full.task"
    for f in (opt, env):
        f.write_bytes(b"PK")
    monkeypatch.setenv(ENV_MODEL, str(env))
    assert resolve_model(opt, cache_dir=cache) == opt
    assert resolve_model(None, cache_dir=cache) == env
    monkeypatch.delenv(ENV_MODEL)
    with pytest.raises(ConfigError, match=ENV_MODEL):
        resolve_model(None, cache_dir=cache, download=False, shared_root=None)
    cached.parent.mkdir(parents=True)
    cached.write_bytes(b"PK")
    assert resolve_model(None, cache_dir=cache, download=False) == cached
    with pytest.raises(ConfigError, match="no such pose model"):
        resolve_model(tmp_path / "missing.task")
    monkeypatch.setenv(ENV_MODEL, str(tmp_path / "missing.task"))
    with pytest.raises(ConfigError, match=ENV_MODEL):
        resolve_model(None, cache_dir=cache)


def test_model_lookup_each_step_with_a_missing_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """option -> $KINEMIMIC_POSE_MODEL -> user cache -> shared models folder -> download; each step tried with
    its file missing, then present."""
    monkeypatch.delenv(ENV_MODEL, raising=False)
    cache, shared = tmp_path / "cache", tmp_path / "shared"
    cached = cache / "models" / "pose_landmarker_full.task"
    in_shared = shared / "models" / "mediapipe" / "pose_landmarker_full.task"
    source = tmp_path / "served.task"  # what the "download" serves (a local URL: no network)
    source.write_bytes(b"PK\x03\x04 a model")
    absent_url = (tmp_path / "nowhere.task").as_uri()
    kw = {"cache_dir": cache, "shared_root": shared}

    # nothing anywhere, the download fails: the error lists every place tried, in order
    with pytest.raises(ConfigError) as ei:
        resolve_model(None, url=absent_url, **kw)
    msg = str(ei.value)
    places = ["?model=PATH", ENV_MODEL, str(cached), str(in_shared), "download from " + absent_url]
    assert all(p in msg for p in places), msg
    assert [msg.index(p) for p in places] == sorted(msg.index(p) for p in places)
    assert not cached.exists()  # a failed download leaves nothing in the cache
    with pytest.raises(ConfigError, match=r"shared folder \(not found\).*download \(off\)"):
        resolve_model(None, download=False, cache_dir=cache, shared_root=None)
    # the download, when nothing is kept anywhere: into the cache
    assert resolve_model(None, url=source.as_uri(), **kw) == cached
    cached.unlink()
    # the shared folder comes before any download (the URL is never tried)
    in_shared.parent.mkdir(parents=True)
    in_shared.write_bytes(b"PK shared")
    assert resolve_model(None, url=absent_url, **kw) == in_shared
    # the user cache comes before the shared folder
    cached.write_bytes(b"PK cached")
    assert resolve_model(None, url=absent_url, **kw) == cached
    # the variable comes before the cache; set to a missing file, it is an error naming it (not skipped)
    env = tmp_path / "env.task"
    monkeypatch.setenv(ENV_MODEL, str(env))
    with pytest.raises(ConfigError, match=f"{ENV_MODEL}=.*no such pose model"):
        resolve_model(None, **kw)
    env.write_bytes(b"PK env")
    assert resolve_model(None, **kw) == env
    # the option comes first; a missing one is an error naming it
    opt = tmp_path / "opt.task"
    with pytest.raises(ConfigError, match="model=.*no such pose model"):
        resolve_model(opt, **kw)
    opt.write_bytes(b"PK opt")
    assert resolve_model(opt, **kw) == opt


def test_the_shared_model_is_found_through_kinemimic_shared(shared: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(ENV_MODEL, raising=False)
    monkeypatch.setenv("KINEMIMIC_SHARED", str(shared))
    empty_cache = Path(pytest.importorskip("tempfile").mkdtemp())
    got = resolve_model(None, cache_dir=empty_cache, download=False)
    assert got == shared / "models" / "mediapipe" / "pose_landmarker_full.task"


def test_download_path_with_a_local_url(shared: Path, tmp_path: Path) -> None:
    model = shared / "models" / "mediapipe" / "pose_landmarker_full.task"
    cache = tmp_path / "cache"
    got = resolve_model(None, cache_dir=cache, url=model.as_uri(), shared_root=None)  # the download path, offline
    assert got == cache / "models" / "pose_landmarker_full.task"
    assert got.read_bytes() == model.read_bytes()
    bad = tmp_path / "bad.task"
    bad.write_text("<html>not found</html>")
    with pytest.raises(KinemimicError, match="not a MediaPipe"):
        download_model(bad.as_uri(), tmp_path / "out.task")
    assert not (tmp_path / "out.task").exists()  # a failed download leaves nothing behind
    with pytest.raises(KinemimicError, match="cannot download"):
        download_model((tmp_path / "absent.task").as_uri(), tmp_path / "out.task")


def test_missing_mediapipe_names_the_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "mediapipe", None)
    with pytest.raises(MissingExtraError, match=r"kinemimic\[camera\]") as ei:
        camera.PoseEstimator("whatever.task")
    assert ei.value.module == "mediapipe"


# ------------------------------------------------------------------------------------------------------------
# The real model.


@pytest.fixture(scope="module")
def cv2():
    pytest.importorskip("mediapipe", reason="mediapipe (the camera extra) is not installed")
    return pytest.importorskip("cv2", reason="OpenCV is not installed")


@pytest.fixture(scope="module")
def model(shared: Path, cv2) -> Path:
    p = shared / "models" / "mediapipe" / "pose_landmarker_full.task"
    if not p.is_file():
        pytest.skip(f"{p} not found")
    return p


@pytest.fixture(scope="module")
def bus_rgb(shared: Path, cv2) -> np.ndarray:
    bgr = cv2.imread(str(shared / "data" / "images" / "bus.jpg"))
    assert bgr is not None
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def _check_person(s) -> None:
    p = s.positions
    assert s.tracked
    y = p[:, 1]
    assert y[J.HEAD] > y[J.SHOULDER_CENTER] > y[J.HIP_CENTER] > y[J.KNEE_LEFT] > y[J.ANKLE_LEFT]
    assert p[J.SHOULDER_LEFT, 0] < p[J.SHOULDER_RIGHT, 0]  # facing the camera: left shoulder has smaller x
    assert p[J.HIP_LEFT, 0] < p[J.HIP_RIGHT, 0]
    width = np.linalg.norm(p[J.SHOULDER_LEFT] - p[J.SHOULDER_RIGHT])
    assert 0.2 < width < 0.55, width
    height = p[J.HEAD, 1] - min(p[J.FOOT_LEFT, 1], p[J.FOOT_RIGHT, 1])
    assert 1.2 < height < 2.1, height
    assert 0.5 < p[J.HIP_CENTER, 2] < 15.0
    assert np.mean(s.state == TRACKED) > 0.7


def test_bus_photo_image_mode(model: Path, bus_rgb: np.ndarray) -> None:
    est = camera.PoseEstimator(model, mode="image", num_poses=4)
    try:
        people = est.detect(bus_rgb, t=1.5)
    finally:
        est.close()
    assert len(people) >= 1
    for s in people:
        _check_person(s)
        assert s.t == 1.5
    # The man in the light coat stands left of the image centre: on the sensor's left, positive x.
    assert people[0].positions[J.HIP_CENTER, 0] > 0


def test_bus_photo_two_people_in_crops_are_placed_apart(model: Path, bus_rgb: np.ndarray) -> None:
    """MediaPipe finds one person in the full photo; each half holds one, and their positions differ."""
    est = camera.PoseEstimator(model, mode="image", num_poses=2)
    try:
        found = []
        for x0, x1 in ((0, 470), (200, 810)):
            people = est.detect(np.ascontiguousarray(bus_rgb[:, x0:x1]))
            assert people
            _check_person(people[0])
            found.append(people[0])
    finally:
        est.close()
    assert found[0].body_id != found[1].body_id  # the tracker sees two different people
    assert abs(found[0].positions[J.HIP_CENTER, 0] - found[1].positions[J.HIP_CENTER, 0]) > 0.2


def test_video_made_from_the_photo(model: Path, bus_rgb: np.ndarray, tmp_path: Path, cv2) -> None:
    path = tmp_path / "bus.avi"
    h, w = bus_rgb.shape[:2]
    small = cv2.resize(cv2.cvtColor(bus_rgb, cv2.COLOR_RGB2BGR), (w // 2, h // 2))
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (w // 2, h // 2))
    if not writer.isOpened():
        pytest.skip("OpenCV cannot write an MJPG video here")
    n = 6
    for i in range(n):
        writer.write(np.roll(small, 2 * i, axis=1))  # the camera pans slightly
    writer.release()

    from kinemimic.sources.live import parse_source

    src = parse_source(f"video:{path}?model={model}&realtime=0&num_poses=2")
    assert isinstance(src, camera.VideoSource)
    src.start()
    frames = []
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline:
        f = src.get()
        if f is not None:
            frames.append(f)
            continue
        if src.done:
            break
        time.sleep(0.01)
    src.close()
    assert src.error is None, src.error
    assert len(frames) == n
    assert np.allclose([f.bodies[0].t for f in frames if f.bodies][:2], [0.0, 0.1])
    with_people = [f for f in frames if f.bodies]
    assert len(with_people) >= n - 1
    for f in with_people:
        _check_person(f.bodies[0])
    assert len({f.bodies[0].body_id for f in with_people}) == 1  # one person, one id across frames


def test_video_source_errors(model: Path, tmp_path: Path) -> None:
    from kinemimic.errors import InputFormatError

    with pytest.raises(InputFormatError, match="no such video"):
        camera.VideoSource(tmp_path / "none.mp4", model=str(model))
    junk = tmp_path / "junk.mp4"
    junk.write_bytes(b"not a video")
    with pytest.raises(InputFormatError, match="cannot open"):
        camera.VideoSource(junk, model=str(model))


def test_a_missing_camera_fails_before_any_model_is_needed(
    cv2, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    from kinemimic.sources.live import parse_source

    monkeypatch.delenv(ENV_MODEL, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))  # an empty cache: a model lookup would download
    with pytest.raises(ConfigError, match="cannot open camera 97"):
        parse_source("camera:97")
    assert not any(tmp_path.iterdir())
