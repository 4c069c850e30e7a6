"""The motion studio in a real headless Chromium (Playwright driving the system chromium, WebGL by swiftshader).

One studio (in-process, a free 127.0.0.1 port, a temporary library) and one page serve the tests in order:
the page loads and its 3D canvas shows the robot; a take recorded from an MSRC-12 file becomes a clip; a trim
on the timeline shortens it; the check marks the fall of a motion made to fall. Screenshots go to the test's
temporary folder as artefacts.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("viser")
playwright_api = pytest.importorskip("playwright.sync_api")

from kinemimic.motion import Motion  # noqa: E402
from kinemimic.robot import RobotModel  # noqa: E402

CHROMIUM = "/usr/bin/chromium"
ARGS = [
    "--headless=new",
    "--no-sandbox",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
VIEWPORT = {"width": 640, "height": 420}
#: Generous: WebGL under swiftshader on a busy 2-core machine draws a frame in seconds.
SLOW_MS = 120_000

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(not os.path.exists(CHROMIUM), reason="no system chromium at /usr/bin/chromium"),
]


@pytest.fixture(scope="module")
def artefacts(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("studio-screens")
    print(f"studio screenshots: {d}")
    return d


@pytest.fixture(scope="module")
def msrc12_csv(shared: Path) -> Path:
    path = shared / "data" / "msrc12" / "P1_2_3_p08.csv"
    if not path.is_file():
        pytest.skip(f"{path.name} not in the shared data")
    return path


@pytest.fixture(scope="module")
def robot() -> RobotModel:
    return RobotModel.load("mbot")


@pytest.fixture(scope="module")
def studio(robot: RobotModel, tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    from kinemimic.studio.app import Studio

    lib = tmp_path_factory.mktemp("library")
    s = Studio(robot, lib, port=0, sink="null")
    yield s
    s.close()


@pytest.fixture(scope="module")
def page(studio):  # type: ignore[no-untyped-def]
    with playwright_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        pg = browser.new_page(viewport=VIEWPORT, device_scale_factor=1)
        pg.set_default_timeout(SLOW_MS)
        pg.goto(studio.url)
        pg.get_by_role("button", name="Start live", exact=True).wait_for()
        yield pg
        browser.close()


def _wait(cond, timeout_s: float = 60.0, what: str = "") -> None:  # type: ignore[no-untyped-def]
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if cond():
            return
        time.sleep(0.2)
    raise AssertionError(f"timed out waiting for {what}")


def _canvas_rgb(page, path: Path) -> np.ndarray:  # type: ignore[no-untyped-def]
    from PIL import Image

    page.locator("canvas").first.screenshot(path=str(path), timeout=SLOW_MS)
    return np.asarray(Image.open(path).convert("RGB")).astype(np.int16)


def _text_field(page, label: str):  # type: ignore[no-untyped-def]
    """The input beside a viser GUI label."""
    return page.locator(f"xpath=//*[normalize-space(text())='{label}']/following::input[1]").first


def test_page_loads_and_canvas_shows_the_robot(page, studio, artefacts: Path) -> None:  # type: ignore[no-untyped-def]
    assert page.locator("canvas").count() >= 1
    assert page.get_by_text("kinemimic studio").first.is_visible()
    time.sleep(1.0)
    shown = _canvas_rgb(page, artefacts / "robot-shown.png")
    page.get_by_text("Show robot", exact=True).click()
    _wait(lambda: not studio.show_robot.value, 30, "the Show robot box to clear")
    time.sleep(1.5)
    hidden = _canvas_rgb(page, artefacts / "robot-hidden.png")
    page.get_by_text("Show robot", exact=True).click()
    _wait(lambda: studio.show_robot.value, 30, "the Show robot box to tick")
    assert shown.shape == hidden.shape
    diff = np.abs(shown - hidden).sum(axis=2) > 30
    # the robot is drawn where its pixels differ from the floor behind it: a compact blob of a few hundred
    # pixels or more, not scattered noise
    assert diff.sum() > 300, f"only {diff.sum()} pixels change when the robot is hidden"
    ys, xs = np.nonzero(diff)
    h, w = diff.shape
    assert (ys.max() - ys.min()) < 0.9 * h and (xs.max() - xs.min()) < 0.9 * w
    # shown and hidden differ in colour there: the robot's grey, not the background's white
    assert shown[diff].mean() < hidden[diff].mean()


def test_record_from_a_file_source_becomes_a_clip(page, studio, msrc12_csv, artefacts: Path) -> None:  # type: ignore[no-untyped-def]
    src = _text_field(page, "Source")
    src.fill(f"file:{msrc12_csv}")
    src.press("Enter")
    _wait(lambda: studio.source_text.value == f"file:{msrc12_csv}", 30, "the source field to reach the server")
    page.get_by_role("button", name="Start live", exact=True).click()
    _wait(lambda: studio.live is not None and studio.live.state.skeleton is not None, 90, "live skeletons")
    # the pipeline's state while imitating: support foot, stability, COM margin
    page.get_by_text("COM margin").first.wait_for()
    live_line = page.get_by_text("COM margin").first.inner_text()
    assert "support" in live_line and "stability" in live_line
    page.get_by_role("button", name="Record", exact=True).click()
    _wait(lambda: studio.live.state.recording, 30, "the take to start")
    _wait(lambda: studio.live.state.frames_recorded >= 40, 90, "a take of 40 ticks")
    page.get_by_role("button", name="Stop recording", exact=True).click()
    _wait(lambda: studio.clip is not None and studio.clip.startswith("take-"), 60, "the take to become a clip")
    page.get_by_role("button", name="Stop live", exact=True).click()
    clip_dir = studio.library.clip_dir(studio.clip)
    for f in ("motion.npz", "skeleton.npz", "meta.json"):
        assert (clip_dir / f).is_file(), f
    m = Motion.load(clip_dir / "motion.npz")
    assert m.robot == "mbot" and len(m) >= 40 and m.duration_s >= 0.7
    assert np.ptp(m.q, axis=0).max() > 0.05  # it imitated someone: the joints moved
    seq = studio.library.load_skeleton(studio.clip)
    assert seq is not None and len(seq) >= 20
    page.get_by_text(f"**{studio.clip}**".strip("*")).first.wait_for()
    page.screenshot(path=str(artefacts / "recorded.png"), timeout=SLOW_MS)


def test_trim_on_the_timeline_changes_the_duration(page, studio, msrc12_csv, artefacts: Path) -> None:  # type: ignore[no-untyped-def]
    if studio.clip is None:  # run on its own: a clip from the recording
        studio.import_file(msrc12_csv.name, msrc12_csv.read_bytes())
    before = studio.motion.duration_s
    lo, hi = 0.1, round(0.1 + before / 2, 2)
    start, end = _text_field(page, "Range start (s)"), _text_field(page, "Range end (s)")
    start.fill(str(lo))
    start.press("Tab")
    end.fill(str(hi))
    end.press("Tab")
    _wait(lambda: abs(studio.range_end.value - hi) < 1e-6 and abs(studio.range_start.value - lo) < 1e-6, 30,
          "the range to reach the server")  # fmt: skip
    page.get_by_role("button", name="Trim to range", exact=True).click()
    _wait(lambda: studio.motion.duration_s < before - 0.2 * before, 30, "the trim")
    # the clip on disk follows the edit (written by the page's worker, so not at once)
    _wait(lambda: abs(studio.library.load_motion(studio.clip).duration_s - (hi - lo)) < 0.05, 30,
          "the trimmed clip on disk")  # fmt: skip
    on_disk = studio.library.load_motion(studio.clip)
    assert on_disk.duration_s == pytest.approx(hi - lo, abs=0.05)
    page.get_by_text(f"duration {studio.motion.duration_s:.2f} s").first.wait_for()
    page.screenshot(path=str(artefacts / "trimmed.png"), timeout=SLOW_MS)
    page.get_by_role("button", name="Undo", exact=True).click()
    _wait(lambda: studio.motion.duration_s == pytest.approx(before), 30, "the undo")


def _falling_motion(robot: RobotModel) -> Motion:
    """Standing, then both ankles pitched to their limit over a second: the robot tips over."""
    t = np.arange(0.0, 3.0, 0.02)
    q = np.tile(robot.standing_q, (len(t), 1))
    w = np.clip((t - 0.5) / 1.0, 0.0, 1.0)
    for role in ("l_ankle_pitch", "r_ankle_pitch"):
        i = robot.roles[role]
        q[:, i] = (1 - w) * robot.standing_q[i] + w * robot.lower_rad[i]
    return Motion(t=t, q=q, joint_names=robot.joint_names, fps=50.0, robot=robot.name)


def test_check_marks_the_fall(page, studio, robot: RobotModel, tmp_path: Path, artefacts: Path) -> None:  # type: ignore[no-untyped-def]
    path = _falling_motion(robot).save(tmp_path / "tip-over.npz")
    with page.expect_file_chooser() as fc:
        page.get_by_role("button", name="Import file", exact=True).click()
    fc.value.set_files(str(path))
    _wait(lambda: studio.clip == "tip-over", 60, "the import")
    page.get_by_role("button", name="Check", exact=True).click()
    _wait(lambda: any(m["kind"] == "fall" for m in studio.marks), 60, "the check")
    fall = next(m for m in studio.marks if m["kind"] == "fall")
    assert 0.5 < fall["t"] < 3.0
    button = page.get_by_role("button", name=f"✖ fall at {fall['t']:.2f} s")
    button.wait_for()
    button.click()  # the mark moves the playhead there
    _wait(lambda: abs(studio.t - fall["t"]) < 0.05, 30, "the playhead at the fall")
    page.screenshot(path=str(artefacts / "checked.png"), timeout=SLOW_MS)


def test_uploads_stay_inside_the_library(studio, robot: RobotModel, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    from kinemimic.errors import InputFormatError

    outside = studio.library.root.parent
    before = set(outside.iterdir())
    name = studio.import_file("../../escape.npz", _falling_motion(robot).save(tmp_path / "x.npz").read_bytes())
    assert studio.library.clip_dir(name).is_relative_to(studio.library.root)
    with pytest.raises(InputFormatError):
        studio.import_file("../not-a-motion.npz", b"not a zip")
    assert set(outside.iterdir()) == before


def test_command_prints_its_url_and_stops_on_ctrl_c(tmp_path: Path) -> None:
    import signal
    import subprocess
    import sys
    import urllib.request

    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    cmd = [sys.executable, "-m", "kinemimic.cli", "studio", "--port", "0", "--library", str(tmp_path / "lib")]
    # SIGINT as Ctrl-C sends it, even when these tests run as a background job (which starts with it ignored)
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))  # fmt: skip
    try:
        line = ""
        t_end = time.monotonic() + 120
        while time.monotonic() < t_end and not line.startswith("kinemimic studio: http://"):
            line = proc.stdout.readline()  # type: ignore[union-attr]
            assert line or proc.poll() is None, proc.stderr.read()  # type: ignore[union-attr]
        url = line.split()[2]
        assert url.startswith("http://127.0.0.1:")
        assert urllib.request.urlopen(url, timeout=30).status == 200
        proc.send_signal(signal.SIGINT)
        assert proc.wait(60) == 0
        assert "stopped" in proc.stderr.read()  # type: ignore[union-attr]
    finally:
        if proc.poll() is None:
            proc.kill()
    assert (tmp_path / "lib" / "clips").is_dir()


def test_a_sink_failing_mid_play_stops_the_play(robot: RobotModel) -> None:
    """A serial link whose other end goes away mid-play: the play stops and says which sink failed."""
    import pty

    from kinemimic.studio.live import PlaySession

    master, slave = pty.openpty()
    device = os.ttyname(slave)
    m = _falling_motion(robot)
    session = PlaySession(m, robot, (f"serial:{device}?protocol=native&baud=115200", "null"))
    session.start()
    _wait(lambda: session.state.q is not None, 30, "the play to start")
    time.sleep(1.0)
    os.close(master)
    os.close(slave)
    _wait(lambda: not session.running, 30, "the play to stop")
    assert session.state.error is not None and device in session.state.error
    assert session.state.reason == "sink failed"


def test_a_new_studio_on_the_library_loses_no_edit(robot: RobotModel, tmp_path: Path) -> None:
    """Edits are journalled: a studio started again on the same library (a closed tab, a stopped server)
    opens the clip as edited, and undo still reaches the state before."""
    from kinemimic.studio.app import Studio

    lib = tmp_path / "lib"
    motion_bytes = _falling_motion(robot).save(tmp_path / "m.npz").read_bytes()
    a = Studio(robot, lib, port=0)
    try:
        name = a.import_file("clip.npz", motion_bytes)
        a.edit("trim", start=0.0, end=1.5)
        a.edit("mirror", groups=None)
        edited = a.motion
    finally:
        a.close()
    b = Studio(robot, lib, port=0)
    try:
        assert b.clip == name
        assert b.motion.duration_s == pytest.approx(1.5, abs=0.03)
        np.testing.assert_allclose(b.motion.q, edited.q)
        b.undo()
        b.undo()
        assert b.motion.duration_s == pytest.approx(_falling_motion(robot).duration_s, abs=0.03)
    finally:
        b.close()


def test_a_video_source_shows_its_frame_with_the_landmarks(robot: RobotModel, shared: Path) -> None:
    """Live from a video: the page gets the camera frame, and the skeleton the pose model found in it is drawn
    on the frame where the person is (the drawn pixels lie on the found body's image, not elsewhere)."""
    pytest.importorskip("mediapipe")
    from kinemimic.studio.live import LiveSession, frame_with_landmarks

    video = shared / "data" / "video" / "sports2d_demo.mp4"
    model = shared / "models" / "mediapipe" / "pose_landmarker_full.task"
    if not (video.is_file() and model.is_file()):
        pytest.skip("no shared demo video or pose model")
    live = LiveSession(robot, f"video:{video}?model={model}")
    live.start()
    try:
        _wait(lambda: live.state.frame_count >= 5 and live.state.frame_bodies, 90, "video frames with a body")
        st = live.state
        frame, bodies = st.frame, st.frame_bodies
    finally:
        live.stop()
    drawn = frame_with_landmarks(frame, bodies, st.fov_deg, max_width=frame.shape[1]).astype(np.int16)
    plain = frame_with_landmarks(frame, [], st.fov_deg, max_width=frame.shape[1]).astype(np.int16)
    changed = np.abs(drawn - plain).sum(axis=2) > 60
    assert changed.sum() > 100
    ys, xs = np.nonzero(changed)
    # a person, not the whole image: the drawing spans well under the frame's width
    assert xs.max() - xs.min() < 0.6 * frame.shape[1]


def test_a_bad_clip_is_reported_and_the_rest_of_the_library_loads(
    robot: RobotModel, tmp_path: Path, shared: Path
) -> None:
    """(``shared``: the OP3's model is in the shared models folder.)"""
    from kinemimic.editing import ClipLibrary
    from kinemimic.studio.app import Studio

    lib = ClipLibrary(tmp_path / "lib")
    other = RobotModel.load("op3")
    lib.save_clip("a-op3-clip", Motion(t=np.arange(10) / 50, q=np.tile(other.standing_q, (10, 1)),
                  joint_names=other.joint_names, fps=50.0, robot=other.name))  # fmt: skip
    lib.save_clip("good", _falling_motion(robot))
    (lib.clip_dir("broken")).mkdir()
    (lib.clip_dir("broken") / "motion.npz").write_bytes(b"not a zip archive")
    s = Studio(robot, lib.root, port=0)
    try:
        assert "broken" in s.library_problems.content
        assert s.clip == "good" and s.motion.duration_s > 2.5  # the first clip for this robot opens
        s._guarded(lambda _: s.open_clip("a-op3-clip"))(None)  # as a click on it in the page
        assert "op3" in s.message.content and s.clip == "good"
        assert (lib.clip_dir("broken") / "motion.npz").read_bytes() == b"not a zip archive"
        s.switch_robot("op3")  # the page's robot menu
        assert s.clip == "a-op3-clip"
        assert set(s.joint_sliders) == set(other.joint_names)
        assert s.view.geom_count > 0
    finally:
        s.close()


def test_every_kind_of_geom_has_a_mesh_in_its_own_frame() -> None:
    import mujoco

    from kinemimic.studio.scene import geom_mesh

    xml = """<mujoco><asset><mesh name="tet" vertex="0 0 0  0.1 0 0  0 0.1 0  0 0 0.1"/></asset><worldbody>
      <geom type="plane" size="1 1 0.1"/>
      <body><geom type="box" size="0.1 0.2 0.3"/><geom type="sphere" size="0.05"/>
        <geom type="capsule" size="0.02 0.1"/><geom type="cylinder" size="0.03 0.04"/>
        <geom type="ellipsoid" size="0.01 0.02 0.03"/><geom type="mesh" mesh="tet"/></body>
    </worldbody></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    assert geom_mesh(m, 0) is None  # the floor is a grid
    half = {1: (0.1, 0.2, 0.3), 2: (0.05,) * 3, 3: (0.02, 0.02, 0.12), 4: (0.03, 0.03, 0.04), 5: (0.01, 0.02, 0.03)}
    for g, h in half.items():
        v, f = geom_mesh(m, g)
        assert f.shape[1] == 3 and f.max() < len(v)
        np.testing.assert_allclose(np.abs(v).max(axis=0), h, rtol=0.02)  # the geom's extent, centred
    v, f = geom_mesh(m, 6)
    assert len(v) == 4 and len(f) == 4  # the model's own mesh (MuJoCo recentres it in the geom's frame)
    np.testing.assert_allclose(v, m.mesh_vert[: m.mesh_vertnum[0]])


def test_the_view_poses_every_geom_by_forward_kinematics(robot: RobotModel) -> None:
    import contextlib
    import io

    import mujoco
    import viser

    from kinemimic.studio.scene import RobotView

    with contextlib.redirect_stdout(io.StringIO()):
        server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        view = RobotView(server.scene, robot)
        m = robot.model
        kinds = m.geom_type[m.geom_type != mujoco.mjtGeom.mjGEOM_PLANE]
        capsules = int((kinds == mujoco.mjtGeom.mjGEOM_CAPSULE).sum())
        n = {k: len(h.batched_positions) for k, h in view.batches.items()}
        assert view.geom_count == len(kinds)
        assert n["box"] == int((kinds == mujoco.mjtGeom.mjGEOM_BOX).sum())
        assert n["sphere"] == int((kinds == mujoco.mjtGeom.mjGEOM_SPHERE).sum()) + 2 * capsules
        q = robot.standing_q.copy()
        q[robot.roles["l_shoulder_pitch"]] = -1.2
        view.show(q)
        d = mujoco.MjData(m)
        d.qpos[:] = robot.qpos(q)
        mujoco.mj_kinematics(m, d)
        boxes = np.flatnonzero(m.geom_type == mujoco.mjtGeom.mjGEOM_BOX)
        lift = -d.site_xpos[[robot.sites["l_sole"], robot.sites["r_sole"]], 2].min()
        np.testing.assert_allclose(view.batches["box"].batched_positions, d.geom_xpos[boxes] + [0, 0, lift], atol=1e-5)
    finally:
        with contextlib.redirect_stdout(io.StringIO()):
            server.stop()


def test_a_dragged_hand_or_foot_target_is_reached_by_its_chain_alone(robot: RobotModel) -> None:
    from kinemimic.studio import backend

    rng = np.random.default_rng(3)
    for site, chain in backend.TARGET_CHAINS.items():
        idx = [robot.joint_names.index(n) for n in backend.chains(robot)[chain]]
        lo, hi = robot.lower_rad[idx], robot.upper_rad[idx]
        q_true = robot.standing_q.copy()
        q_true[idx] = np.clip(robot.standing_q[idx] + rng.uniform(-0.4, 0.4, len(idx)), lo, hi)
        target = robot.site(site, q_true)  # reachable by construction
        q = backend.reach(robot, robot.standing_q, site, target)
        assert np.linalg.norm(robot.site(site, q) - target) < 2e-3, site
        others = np.setdiff1d(np.arange(robot.n), idx)
        np.testing.assert_array_equal(q[others], robot.standing_q[others])
        assert np.all(q[idx] >= lo - 1e-12) and np.all(q[idx] <= hi + 1e-12)


def test_stop_ramps_the_played_clip_to_the_safe_pose(robot: RobotModel) -> None:
    from kinemimic.studio.live import PlaySession

    m = _falling_motion(robot)
    session = PlaySession(m, robot, ("sim",))
    session.start()
    _wait(lambda: session.state.t > 3.4, 30, "the play to get into the clip (after its 1.5 s ramp in)")
    assert np.abs(session.state.q - robot.standing_q).max() > 0.3  # the ankles tilted, far from standing
    session.stop()
    _wait(lambda: not session.running, 30, "the ramp to end")
    assert session.state.reason == "stop" and session.state.error is None
    np.testing.assert_allclose(session.state.q, robot.standing_q, atol=1e-9)


def test_a_video_file_imports_as_a_clip_with_its_skeleton(
    studio, shared: Path, monkeypatch: pytest.MonkeyPatch
) -> None:  # type: ignore[no-untyped-def]
    pytest.importorskip("mediapipe")
    video = shared / "data" / "video" / "sports2d_demo.mp4"
    model = shared / "models" / "mediapipe" / "pose_landmarker_full.task"
    if not (video.is_file() and model.is_file()):
        pytest.skip("no shared demo video or pose model")
    monkeypatch.setenv("KINEMIMIC_POSE_MODEL", str(model))
    name = studio.import_file(video.name, video.read_bytes())
    seq = studio.library.load_skeleton(name)
    m = studio.library.load_motion(name)
    assert seq is not None and seq.tracked.sum() > 0.3 * len(seq)
    assert m.duration_s == pytest.approx(seq.t[-1] - seq.t[0], abs=0.1)
    assert np.ptp(m.q, axis=0).max() > 0.1  # the person moved, and so does the robot
