"""The editing core: the edits' properties (hypothesis), the library's confinement, the session's undo and
journal, programs, the check's self-collisions and falls, and ``kinemimic edit`` on bad input."""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from kinemimic import editing as E
from kinemimic.cli import main
from kinemimic.errors import InputFormatError
from kinemimic.motion import Motion
from kinemimic.robot import RobotModel

FAST = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
FEW = settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@pytest.fixture(scope="module")
def robot() -> RobotModel:
    return RobotModel.load("mbot")


_ROBOT = RobotModel.load("mbot")


def make_motion(q: np.ndarray, fps: float, robot: RobotModel = _ROBOT) -> Motion:
    return Motion(t=np.arange(len(q)) / fps, q=q, joint_names=robot.joint_names, fps=fps, robot=robot.name)


@st.composite
def motions(draw: st.DrawFn, min_frames: int = 2, max_frames: int = 90) -> Motion:
    """A motion of mbot: any angles within the limits (jumps included), at 25, 30 or 50 fps."""
    T = draw(st.integers(min_frames, max_frames))
    fps = draw(st.sampled_from([25.0, 30.0, 50.0]))
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    lo, hi = _ROBOT.lower_rad, _ROBOT.upper_rad
    smooth = draw(st.booleans())
    if smooth:
        t = np.arange(T) / fps
        amp = rng.uniform(0, 0.6, _ROBOT.n)
        freq = rng.uniform(0.2, 2.0, _ROBOT.n)
        ph = rng.uniform(0, 2 * np.pi, _ROBOT.n)
        q = np.clip(_ROBOT.standing_q + amp * np.sin(2 * np.pi * freq * t[:, None] + ph), lo, hi)
    else:
        q = rng.uniform(lo, hi, (T, _ROBOT.n))
    return make_motion(q, fps)


def same(a: Motion, b: Motion) -> None:
    assert len(a) == len(b)
    np.testing.assert_allclose(a.t - a.t[0], b.t - b.t[0], atol=1e-9)
    np.testing.assert_allclose(a.q, b.q, atol=1e-12)


# ------------------------------------------------------------------------------------------------ the edits


@FAST
@given(m=motions(), u=st.floats(0.0, 1.0))
def test_split_then_join_gives_the_original(m: Motion, u: float) -> None:
    rel = m.t - m.t[0]
    k = 1 + int(u * (len(m) - 2))  # a frame other than the first
    a, b = E.split(m, float(rel[k]))
    assert len(a) == k and len(b) == len(m) - k
    same(E.concat(a, b, 0.0), m)


@FAST
@given(m=motions(min_frames=3), u=st.floats(0.0, 1.0))
def test_trim_then_join_gives_the_original(m: Motion, u: float) -> None:
    rel = m.t - m.t[0]
    k = int(u * (len(m) - 2))
    first = E.trim(m, 0.0, float(rel[k]))
    rest = E.trim(m, float(rel[k + 1]), None)
    same(E.concat(first, rest, 0.0), m)


@FAST
@given(m=motions(min_frames=4), u=st.floats(0.0, 1.0), v=st.floats(0.0, 1.0))
def test_delete_range_is_the_parts_either_side(m: Motion, u: float, v: float) -> None:
    rel = m.t - m.t[0]
    i, j = sorted((1 + int(u * (len(m) - 3)), 1 + int(v * (len(m) - 3))))
    out = E.delete_range(m, float(rel[i]), float(rel[j]))
    assert len(out) == len(m) - (j - i + 1)
    np.testing.assert_array_equal(out.q, np.concatenate([m.q[:i], m.q[j + 1 :]]))


@FAST
@given(m=motions(), groups=st.sampled_from([None, ["arms"], ["legs"], ["trunk", "head"], ["arms", "legs"]]))
def test_mirror_twice_is_the_identity(m: Motion, groups: list[str] | None) -> None:
    twice = E.mirror(E.mirror(m, _ROBOT, groups), _ROBOT, groups)
    np.testing.assert_array_equal(twice.q, m.q)
    np.testing.assert_array_equal(twice.com, m.com)
    assert twice.mode == m.mode


def test_mirror_swaps_left_and_right(robot: RobotModel) -> None:
    q = np.tile(robot.standing_q, (5, 1))
    q[:, robot.roles["l_shoulder_roll"]] = np.deg2rad(40)
    m = E.mirror(make_motion(q, 50.0), robot)
    assert np.allclose(m.q[:, robot.roles["r_shoulder_roll"]], -np.deg2rad(40))
    assert np.allclose(m.q[:, robot.roles["l_shoulder_roll"]], 0)
    # only the legs: the arms keep their angles
    legs = E.mirror(make_motion(q, 50.0), robot, ["legs"])
    assert np.allclose(legs.q[:, robot.roles["l_shoulder_roll"]], np.deg2rad(40))


@FAST
@given(m=motions(), x=st.floats(0.1, 8.0))
def test_speed_keeps_every_joint_within_its_velocity_limit(m: Motion, x: float) -> None:
    res = E.speed(m, x, _ROBOT)
    out = res.motion
    v = np.abs(np.diff(out.q, axis=0)) / np.diff(out.t)[:, None]
    assert np.all(v <= _ROBOT.max_velocity_rad_s * (1 + 1e-6))
    assert E.velocity_limit_hits(out, _ROBOT) == []
    # the same path: first and last poses kept, the rate kept, never faster than asked
    np.testing.assert_allclose(out.q[0], m.q[0], atol=1e-12)
    np.testing.assert_allclose(out.q[-1], m.q[-1], atol=1e-9)
    assert out.fps == m.fps
    assert out.duration_s >= m.duration_s / x - 1e-9
    if not res.stretched:
        assert out.duration_s <= m.duration_s / x + 1.0 / m.fps + 1e-9


def test_speed_half_plays_twice_as_long(robot: RobotModel) -> None:
    t = np.arange(100) / 50.0
    q = np.tile(robot.standing_q, (100, 1))
    q[:, robot.roles["l_elbow"]] = 0.3 * np.sin(2 * t)
    res = E.speed(make_motion(q, 50.0), 0.5, robot)
    assert res.stretched == ()
    assert res.motion.duration_s == pytest.approx(2 * 99 / 50.0, abs=1 / 50.0)
    # a fast jump sped up: slowed where needed, and said so
    q2 = np.tile(robot.standing_q, (50, 1))
    q2[25:, robot.roles["l_elbow"]] = 1.0
    res2 = E.speed(make_motion(q2, 50.0), 4.0, robot)
    assert res2.stretched and res2.notes


@st.composite
def joins(draw: st.DrawFn) -> tuple[Motion, Motion, float]:
    fps = draw(st.sampled_from([50.0, 100.0]))
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    Ta, Tb = draw(st.integers(20, 80)), draw(st.integers(40, 120))

    def smooth(T: int) -> np.ndarray:
        t = np.arange(T) / fps
        amp = rng.uniform(0, 0.5, _ROBOT.n)
        freq = rng.uniform(0.1, 1.0, _ROBOT.n)
        return rng.uniform(-0.5, 0.5, _ROBOT.n) + amp * np.sin(
            2 * np.pi * freq * t[:, None] + rng.uniform(0, 6, _ROBOT.n)
        )

    a, b = make_motion(smooth(Ta), fps), make_motion(smooth(Tb), fps)
    blend = draw(st.floats(0.1, 0.8)) * b.duration_s
    return a, b, blend


@FAST
@given(j=joins())
def test_a_blend_is_continuous_in_position_and_velocity(j: tuple[Motion, Motion, float]) -> None:
    a, b, blend = j
    out = E.concat(a, b, blend)
    assert len(out) == len(a) + len(b)
    dt = 1.0 / a.fps
    np.testing.assert_allclose(np.diff(out.t), dt, atol=1e-9)
    np.testing.assert_array_equal(out.q[: len(a)], a.q)
    # from blend_s on, b itself
    rb = b.t - b.t[0]
    after = rb >= blend - 1e-9
    np.testing.assert_allclose(out.q[len(a) :][after], b.q[after], atol=1e-12)
    # the transition: a cubic from a's last pose and velocity to b's at blend_s, over h
    h = dt + blend
    p0, p1 = a.q[-1], b.sample(b.t[0] + blend)
    v0 = (a.q[-1] - a.q[-2]) / dt
    v1 = np.gradient(b.q, dt, axis=0)[np.argmin(np.abs(rb - blend))]
    v_ab = np.maximum(np.abs(np.diff(a.q, axis=0)).max(axis=0), np.abs(np.diff(b.q, axis=0)).max(axis=0)) / dt
    v_bound = np.maximum(1.5 * np.abs(p1 - p0) / h + np.abs(v0) + np.abs(v1), v_ab)
    acc_ab = max(np.abs(np.diff(a.q, 2, axis=0)).max(), np.abs(np.diff(b.q, 2, axis=0)).max()) / dt**2
    a_bound = 6 * np.abs(p1 - p0) / h**2 + 4 * (np.abs(v0) + np.abs(v1)) / h + 2 * acc_ab
    k0 = len(a) - 2
    k1 = len(a) + int(np.argmax(after)) + 2
    seg = out.q[k0 : k1 + 1]
    vel = np.diff(seg, axis=0) / dt
    acc = np.diff(seg, 2, axis=0) / dt**2
    # position: no step bigger than the transition's speed allows (a cut would step by |p1 - p0|)
    assert np.all(np.abs(vel) <= v_bound * 1.01 + 1e-9)
    # velocity: no jump bigger than the transition's acceleration allows (a cut would jump by |p1 - p0| / dt)
    assert np.all(np.abs(acc) <= a_bound * 1.01 + 1e-6)


def test_a_cut_would_fail_the_continuity_bound(robot: RobotModel) -> None:
    q = np.tile(robot.standing_q, (50, 1))
    a = make_motion(q, 50.0)
    b = make_motion(q + 0.8, 50.0)
    cut = E.concat(a, b, 0.0)
    smooth = E.concat(a, b, 0.5)
    assert np.abs(np.diff(cut.q, 2, axis=0)).max() > 5 * np.abs(np.diff(smooth.q, 2, axis=0)).max()


def test_concat_of_two_rates_keeps_the_first_rate(robot: RobotModel) -> None:
    t = np.arange(60) / 30.0
    q = np.tile(robot.standing_q, (60, 1))
    q[:, robot.roles["l_elbow"]] = 0.4 * np.sin(t)
    a = make_motion(q, 30.0)
    b = make_motion(np.tile(robot.standing_q, (100, 1)), 50.0)
    out = E.concat(a, b, 0.3)
    assert out.fps == 30.0
    np.testing.assert_allclose(np.diff(out.t), 1 / 30.0, atol=1e-9)
    assert out.duration_s == pytest.approx(a.duration_s + 1 / 30.0 + b.duration_s, abs=1 / 30.0)


@FAST
@given(m=motions(), u=st.floats(0.0, 1.0), data=st.data())
def test_a_keyframe_holds_exactly_at_its_time(m: Motion, u: float, data: st.DataObject) -> None:
    t = u * m.duration_s
    names = data.draw(st.lists(st.sampled_from(_ROBOT.joint_names), min_size=1, max_size=5, unique=True))
    pose = {}
    for n in names:
        j = _ROBOT.joint_names.index(n)
        pose[n] = data.draw(st.floats(float(_ROBOT.lower_rad[j]), float(_ROBOT.upper_rad[j])))
    window = data.draw(st.floats(0.05, 1.0))
    out = E.keyframe(m, t, pose, _ROBOT, window_s=window)
    k = int(np.argmin(np.abs(out.t - out.t[0] - t)))
    assert abs(out.t[k] - out.t[0] - t) <= 1e-9  # a frame at t (inserted when the motion had none)
    for n, v in pose.items():
        assert out.q[k, _ROBOT.joint_names.index(n)] == v
    # the other joints and the frames outside the widest window are the motion's own
    others = [j for j, n in enumerate(_ROBOT.joint_names) if n not in pose]
    rel = out.t - out.t[0]
    orig = np.stack([m.sample(m.t[0] + s) for s in rel])
    np.testing.assert_allclose(out.q[:, others], orig[:, others], atol=1e-9)
    far = np.abs(rel - t) >= E.ops.WIDEN_MAX * window
    np.testing.assert_allclose(out.q[far], orig[far], atol=1e-9)


def test_keyframe_refuses_limits_and_switched_off_groups(robot: RobotModel) -> None:
    m = make_motion(np.tile(robot.standing_q, (50, 1)), 50.0)
    with pytest.raises(E.EditError, match="outside its limits"):
        E.keyframe(m, 0.5, {"l_elbow": 10.0}, robot)
    with pytest.raises(E.EditError, match="switched off"):
        E.keyframe(m, 0.5, {"l_elbow": 0.5}, robot, groups=["legs"])
    assert set(E.joint_groups(robot)["left_arm"]) == {"l_shoulder_pitch", "l_shoulder_roll", "l_elbow"}
    assert E.group_mask(robot, ["arms"]).sum() == 6


def test_limit_hits_name_the_joint_and_time(robot: RobotModel) -> None:
    q = np.tile(robot.standing_q, (50, 1))
    j = robot.roles["l_elbow"]
    q[20:30, j] = robot.upper_rad[j]
    q[40, j] = robot.lower_rad[j]  # a jump across the range in one frame: too fast as well
    hits = E.limit_hits(make_motion(q, 50.0), robot)
    assert [(h.joint, h.kind, h.frames) for h in hits] == [("l_elbow", "upper", 10), ("l_elbow", "lower", 1)]
    assert hits[0].start_s == pytest.approx(0.4)
    vh = E.velocity_limit_hits(make_motion(q, 50.0), robot)
    assert {h.joint for h in vh} == {"l_elbow"}


# ----------------------------------------------------------------------------------------------- the library


def test_library_rejects_names_that_leave_it(tmp_path: Path) -> None:
    lib = E.ClipLibrary(tmp_path / "lib")
    m = make_motion(np.tile(_ROBOT.standing_q, (10, 1)), 50.0)
    outside = tmp_path / "outside"
    outside.mkdir()
    (tmp_path / "lib" / "clips" / "link").symlink_to(outside)
    for bad in ["../x", "..", "/etc/passwd", "a/b", "a\\b", ".hidden", "x/../../y", "", "a..b", "link/../../z"]:
        with pytest.raises(E.LibraryError):
            lib.save_clip(bad, m)
        with pytest.raises(E.LibraryError):
            lib.load_motion(bad)
        with pytest.raises(E.LibraryError):
            lib.program_path(bad)
    with pytest.raises(E.LibraryError, match="outside the library"):
        lib.save_clip("link", m)  # a clip folder that is a link out of the library
    with pytest.raises(E.LibraryError):
        lib.clip_file("ok", "../../etc/passwd")
    assert list(outside.iterdir()) == []
    assert sorted(p.name for p in tmp_path.iterdir()) == ["lib", "outside"]


def test_a_corrupt_clip_is_reported_and_the_rest_untouched(tmp_path: Path) -> None:
    lib = E.ClipLibrary(tmp_path)
    m = make_motion(np.tile(_ROBOT.standing_q, (10, 1)), 50.0)
    lib.save_clip("good", m, thumbnail_png=b"\x89PNG\r\n\x1a\n" + b"\0" * 8)
    lib.save_clip("bad", m)
    lib.save_clip("badmeta", m)
    (tmp_path / "clips" / "bad" / "motion.npz").write_bytes(b"PK\x03\x04 truncated")
    (tmp_path / "clips" / "badmeta" / "meta.json").write_text("{not json")
    before = {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
    scan = lib.scan()
    assert [c.name for c in scan.clips] == ["good"]
    assert scan.clips[0].thumbnail and scan.clips[0].robot == "mbot"
    assert len(scan.problems) == 2 and scan.problems[0].startswith("bad:") and scan.problems[1].startswith("badmeta:")
    assert {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()} == before
    with pytest.raises(InputFormatError):
        lib.load_motion("bad")
    # another robot's clip is refused by name
    other = Motion(t=np.arange(3) / 50, q=np.zeros((3, 2)), joint_names=("a", "b"), fps=50, robot="op3")
    lib.save_clip("op3clip", other)
    with pytest.raises(InputFormatError, match="for robot 'op3'"):
        lib.load_motion("op3clip", _ROBOT)
    # delete moves to the trash
    dest = lib.delete("good")
    assert dest.parent == tmp_path / "trash" and (dest / "motion.npz").is_file()
    assert not lib.exists("good")


def test_clip_keeps_its_skeleton(tmp_path: Path) -> None:
    from kinemimic.sources.choreography import choreography

    seq = choreography()
    lib = E.ClipLibrary(tmp_path)
    lib.save_clip("take", make_motion(np.tile(_ROBOT.standing_q, (10, 1)), 50.0), skeleton=seq, source="choreography")
    back = lib.load_skeleton("take")
    assert back is not None
    np.testing.assert_array_equal(back.positions, seq.positions)
    np.testing.assert_array_equal(back.state, seq.state)
    assert lib.meta("take")["source"] == "choreography"


# ----------------------------------------------------------------------------------------------- the session

OPS = st.sampled_from(
    [
        ("trim", {"start": 0.1, "end": 1.2}),
        ("speed", {"x": 0.5}),
        ("speed", {"x": 3.0}),
        ("mirror", {}),
        ("mirror", {"groups": ["arms"]}),
        ("keyframe", {"t": 0.3, "pose": {"l_elbow": 0.7, "r_knee": 0.4}}),
        ("delete_range", {"start": 0.2, "end": 0.4}),
        ("split_keep", {"t": 0.5, "part": "second"}),
        ("concat", {"clip": "other", "blend_s": 0.2}),
    ]
)


def _session_lib(d: Path, m: Motion) -> E.ClipLibrary:
    lib = E.ClipLibrary(d)
    lib.save_clip("c", m)
    lib.save_clip("other", m)
    return lib


def _long_motion(seed: int) -> Motion:
    rng = np.random.default_rng(seed)
    t = np.arange(100) / 50.0
    q = np.clip(
        _ROBOT.standing_q + 0.4 * np.sin(t[:, None] * rng.uniform(1, 4, _ROBOT.n)), _ROBOT.lower_rad, _ROBOT.upper_rad
    )
    return make_motion(q, 50.0)


def _apply(s: E.EditSession, op: str, p: dict) -> None:
    try:
        s.apply(op, **p)
    except E.EditError:
        pass  # e.g. a trim past the end of an already shortened clip: refused, nothing changes


@FEW
@given(seq=st.lists(OPS, min_size=1, max_size=6), seed=st.integers(0, 1000))
def test_undo_restores_the_state_before(seq: list, seed: int) -> None:
    with tempfile.TemporaryDirectory() as d:
        lib = _session_lib(Path(d), _long_motion(seed))
        s = E.EditSession(lib, "c", _ROBOT)
        history = [s.motion]
        for op, p in seq:
            before = s.motion
            _apply(s, op, p)
            if s.motion is not before:
                history.append(s.motion)
        n = len(history) - 1
        assert len(s.history) == n
        for expected in reversed(history[:-1]):
            s.undo()
            same(s.motion, expected)
            n -= 1
            assert len(s.history) == n
        assert not s.can_undo
        with pytest.raises(E.EditError):
            s.undo()
        for expected in history[1:]:
            s.redo()
            same(s.motion, expected)


@FEW
@given(seq=st.lists(OPS, min_size=1, max_size=6), undos=st.integers(0, 2), seed=st.integers(0, 1000))
def test_journal_replay_after_a_crash_restores_every_change(seq: list, undos: int, seed: int) -> None:
    with tempfile.TemporaryDirectory() as d:
        lib = _session_lib(Path(d), _long_motion(seed))
        s = E.EditSession(lib, "c", _ROBOT)
        states = [s.motion]
        for op, p in seq:
            before = s.motion
            _apply(s, op, p)
            if s.motion is not before:
                states.append(s.motion)
        for _ in range(min(undos, len(states) - 1)):
            s.undo()
        last = s.motion
        # the crash: the process dies before motion.npz is rewritten, in the middle of writing a journal line;
        # the clip joined on is changed afterwards (the journal must not depend on it)
        journal = Path(d) / "clips" / "c" / "journal.jsonl"
        with journal.open("ab") as fh:
            fh.write(b'{"v":1,"kind":"op","op":"tr')
        _long_motion(seed + 1).save(Path(d) / "clips" / "c" / "motion.npz")
        lib.save_clip("other", _long_motion(seed + 2), overwrite=True)
        del s
        s2 = E.EditSession(E.ClipLibrary(d), "c", _ROBOT)
        same(s2.motion, last)
        same(lib.load_motion("c"), last)  # the clip's file is brought up to date
        assert len(s2.problems) == 1 and "torn last line" in s2.problems[0]
        # the history survives too: undo from the restored state goes back through the same states
        if s2.can_undo:
            s2.undo()
            assert any(len(x) == len(s2.motion) and np.allclose(x.q, s2.motion.q) for x in states)
        # and the journal goes on cleanly after the torn line
        s3 = E.EditSession(E.ClipLibrary(d), "c", _ROBOT)
        assert s3.problems == []


def test_a_broken_journal_line_keeps_what_came_before(tmp_path: Path) -> None:
    lib = _session_lib(tmp_path, _long_motion(3))
    s = E.EditSession(lib, "c", _ROBOT)
    s.apply("trim", start=0.2, end=1.5)
    after_trim = s.motion
    s.apply("mirror")
    journal = tmp_path / "clips" / "c" / "journal.jsonl"
    lines = journal.read_text().splitlines()
    journal.write_text(lines[0] + "\n" + "this is not json\n" + lines[1] + "\n")
    s2 = E.EditSession(lib, "c", _ROBOT)
    same(s2.motion, after_trim)
    assert len(s2.problems) == 1 and ":2:" in s2.problems[0]
    assert (tmp_path / "clips" / "c" / "journal.broken.jsonl").is_file()
    s2.apply("speed", x=0.5)
    s3 = E.EditSession(lib, "c", _ROBOT)
    assert s3.problems == []
    same(s3.motion, s2.motion)


def test_session_for_another_robot_is_refused(tmp_path: Path) -> None:
    lib = E.ClipLibrary(tmp_path)
    other = Motion(t=np.arange(3) / 50, q=np.zeros((3, 2)), joint_names=("a", "b"), fps=50, robot="op3")
    lib.save_clip("x", other)
    with pytest.raises(InputFormatError, match="for robot 'op3'"):
        E.EditSession(lib, "x", _ROBOT)


# ------------------------------------------------------------------------------------------------ programs


def test_program_roundtrip_errors_and_expansion(tmp_path: Path, robot: RobotModel) -> None:
    lib = E.ClipLibrary(tmp_path)
    a = make_motion(np.tile(robot.standing_q, (50, 1)), 50.0)
    b = make_motion(np.tile(robot.standing_q, (100, 1)), 50.0)
    lib.save_clip("wave", a)
    lib.save_clip("bow", b)
    text = (
        "# a demo\nkinemimic-program 1\nblend 0.2\nclip wave\npause 1.0\nclip bow speed=2 mirror\nclip wave pause=0.5\n"
    )
    path = lib.program_path("demo")
    path.write_text(text)
    prog = E.load_program(path)
    assert prog.clips == ["wave", "bow", "wave"] and prog.blend_s == 0.2
    again = E.parse_program(Path(E.save_program(prog, tmp_path / "x.program")).read_text())
    assert [(s.clip, s.speed, s.mirror, s.pause_s) for s in again.steps] == [
        (s.clip, s.speed, s.mirror, s.pause_s) for s in prog.steps
    ]
    m, notes = E.program.program_motion(path)
    # frames: wave, 1 s pause, bow at twice the speed, wave, 0.5 s pause
    expected = len(a) + 50 + (len(b) + 1) // 2 + len(a) + 25
    assert abs(len(m) - expected) <= 1
    for bad, line, what in [
        ("clip wave\nclip ../etc\n", 2, "name"),
        ("clip wave\npause -1\n", 2, ">"),
        ("clip wave speed=fast\n", 1, "not a number"),
        ("clip wave\n\nwobble 3\n", 3, "a line is"),
        ("clip wave loud\n", 1, "option"),
        ("clip wave\nkinemimic-program 1\n", 2, "first line"),
    ]:
        with pytest.raises(InputFormatError, match=what) as exc:
            E.parse_program(bad, "p.program")
        assert exc.value.line == line
    path.write_text("clip wave\nclip missing\n")
    with pytest.raises(InputFormatError) as exc:
        E.program.program_motion(path)
    assert exc.value.line == 2 and "missing" in str(exc.value)


@pytest.mark.slow
def test_play_runs_a_program(tmp_path: Path, robot: RobotModel, capsys: pytest.CaptureFixture[str]) -> None:
    lib = E.ClipLibrary(tmp_path)
    q = np.tile(robot.standing_q, (25, 1))
    lib.save_clip("a", make_motion(q, 50.0))
    q2 = np.tile(robot.standing_q, (75, 1))
    q2[:, robot.roles["l_elbow"]] = 0.5
    lib.save_clip("b", make_motion(q2, 50.0))  # 1.5 s: 0.5 s blended in, then a second held
    path = lib.program_path("p")
    path.write_text("clip a\npause 0.2\nclip b\n")
    out = tmp_path / "played.npz"
    rc = main(["play", str(path), "--sink", f"file:{out}", "--sink", "null", "--ramp", "0", "--json"])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["reason"] == "end"
    played = Motion.load(out)
    elbow = played.q[:, robot.roles["l_elbow"]]
    assert elbow[0] == pytest.approx(0.0, abs=1e-9) and elbow.max() == pytest.approx(0.5, abs=1e-3)  # a, then b
    path.write_text("clip a\nclip nope\n")
    assert main(["play", str(path), "--sink", "null"]) == 2
    assert "p.program:2" in capsys.readouterr().err


# ---------------------------------------------------------------------------------------------- the check


def _arm_through_torso(robot: RobotModel) -> Motion:
    """The left arm swung in across the body and back, its elbow bent: the forearm goes through the pelvis."""
    t = np.arange(150) / 50.0
    q = np.tile(robot.standing_q, (150, 1))
    w = np.sin(np.pi * t / t[-1]) ** 2
    q[:, robot.roles["l_shoulder_roll"]] = robot.lower_rad[robot.roles["l_shoulder_roll"]] * w
    q[:, robot.roles["l_elbow"]] = np.deg2rad(20) * w
    return make_motion(q, 50.0, robot)


def test_self_collision_of_an_arm_through_the_torso(robot: RobotModel) -> None:
    from kinemimic.sim.self_collision import self_collisions_kinematic

    m = _arm_through_torso(robot)
    log = self_collisions_kinematic(m.q, m.t, robot)
    bodies = {b for e in log.events for b in e[2:4]}
    assert log.events and "l_forearm" in bodies and bodies & {"pelvis", "chest"}
    assert 0.3 < log.events[0][0] < 1.5  # not at the start (standing), on the way in
    standing = self_collisions_kinematic(np.tile(robot.standing_q, (5, 1)), np.arange(5) / 50, robot)
    assert standing.events == []


@pytest.mark.slow
def test_check_marks_the_collision_and_the_choreography_is_clean(robot: RobotModel) -> None:
    from kinemimic.pipeline import Pipeline, PipelineSettings
    from kinemimic.sources.choreography import choreography, demo_people

    rep = E.check(_arm_through_torso(robot), robot)
    marks = rep.of_kind("self_collision")
    assert marks and any("l_forearm" in m.detail["bodies"] for m in marks)
    assert rep.summary["self_collisions"]["count"] == len(marks)
    # the built-in choreography, as `kinemimic demo` makes it
    demo = Pipeline(robot, PipelineSettings()).run(choreography(body=demo_people()[1][1])).motion
    clean = E.check(demo, robot)
    assert clean.of_kind("self_collision") == []
    assert clean.summary["self_collisions"]["count"] == 0
    assert not clean.fell


def _made_to_fall(robot: RobotModel) -> Motion:
    t = np.arange(200) / 50.0
    q = np.tile(robot.standing_q, (200, 1))
    lean = np.clip((t - 1.0) / 0.3, 0, 1)  # from 1 s: both hips pitched hard forward in 0.3 s, ankles back
    for side in "lr":
        q[:, robot.roles[f"{side}_hip_pitch"]] = -np.deg2rad(80) * lean
        q[:, robot.roles[f"{side}_ankle_pitch"]] = np.deg2rad(40) * lean
    return make_motion(q, 50.0, robot)


@pytest.mark.slow
def test_check_marks_the_fall_of_a_motion_made_to_fall(robot: RobotModel) -> None:
    rep = E.check(_made_to_fall(robot), robot)
    falls = rep.of_kind("fall")
    assert rep.fell and len(falls) == 1 and 1.0 <= falls[0].start_s <= 4.0
    low = rep.of_kind("low_margin")
    assert low and low[0].start_s <= falls[0].start_s


@pytest.mark.slow
def test_make_it_stand_keeps_a_falling_clip_on_its_feet(robot: RobotModel) -> None:
    res = E.make_it_stand(_made_to_fall(robot), robot)
    assert set(res.changed_deg) <= {n for g in ("left_leg", "right_leg") for n in E.joint_groups(robot)[g]}
    assert not E.check(res.motion, robot).fell


@pytest.mark.slow
def test_simulate_json_reports_self_collisions(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = _arm_through_torso(_ROBOT).save(tmp_path / "arm.npz")
    assert main(["simulate", str(path), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)["self_collisions"]
    assert s["count"] >= 1 and 0.3 < s["first_s"][0] < 2.0


def test_make_it_stand_levels_the_feet_of_a_tilted_clip(robot: RobotModel) -> None:
    q = np.tile(robot.standing_q, (50, 1))
    q[:, robot.roles["l_ankle_roll"]] = np.deg2rad(15)  # an edit left one foot rolled
    res = E.make_it_stand(make_motion(q, 50.0), robot)
    assert "l_ankle_roll" in res.changed_deg and res.changed_deg["l_ankle_roll"] > 5
    assert abs(res.motion.q[-1, robot.roles["l_ankle_roll"]]) < np.deg2rad(2)
    assert res.frames_changed > 0


# ------------------------------------------------------------------------------------------------ the CLI


def test_edit_cli_applies_ops_in_order(tmp_path: Path, robot: RobotModel, capsys: pytest.CaptureFixture[str]) -> None:
    t = np.arange(200) / 50.0
    q = np.tile(robot.standing_q, (200, 1))
    q[:, robot.roles["l_elbow"]] = 0.5 * np.sin(t)
    src = make_motion(q, 50.0, robot).save(tmp_path / "in.npz")
    out = tmp_path / "out.npz"
    args = ["edit", str(src), "-o", str(out), "--trim", "1:3", "--speed", "0.5", "--concat", str(src), "--blend", "0.3"]
    assert main([*args, "--keyframe", "1", "l_elbow=30,r_elbow=-10", "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    m = Motion.load(out)
    assert s["frames"] == len(m) and s["robot"] == "mbot" and s["fps"] == 50.0
    assert s["duration_s"] == pytest.approx(4.0 + 0.02 + 3.98, abs=0.03)  # 2 s at half speed, then the 3.98 s clip
    assert np.isclose(m.sample(1.0)[robot.roles["l_elbow"]], np.deg2rad(30))
    assert isinstance(s["limit_hits"], list) and isinstance(s["velocity_limit_hits"], list)
    # the order matters: speed then trim differs from trim then speed
    main(["edit", str(src), "-o", str(out), "--speed", "0.5", "--trim", "1:3", "--json"])
    assert json.loads(capsys.readouterr().out)["duration_s"] == pytest.approx(2.0, abs=0.03)


def test_edit_cli_deletes_a_range_and_joins_the_rest(
    tmp_path: Path, robot: RobotModel, capsys: pytest.CaptureFixture[str]
) -> None:
    t = np.arange(250) / 50.0  # 0 to 4.98 s
    q = np.tile(robot.standing_q, (250, 1))
    j = robot.roles["l_elbow"]
    q[:, j] = np.where(t < 2.0, 0.0, 0.8)  # a step at 2 s, inside the range cut out
    src = make_motion(q, 50.0, robot).save(tmp_path / "in.npz")
    out = tmp_path / "out.npz"
    assert main(["edit", str(src), "-o", str(out), "--delete", "1:3", "--blend", "0.4", "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    m = Motion.load(out)
    assert s["duration_s"] < 4.98 - 1.5  # two seconds gone (less what the blend overlaps)
    np.testing.assert_array_equal(m.q[m.t < 0.99 - 0.4, j], 0.0)  # before the cut, untouched
    assert np.isclose(m.q[-1, j], 0.8)  # after it, what followed
    assert s["velocity_limit_hits"] == []  # the join is blended within the velocity limits
    assert main(["edit", str(src), "-o", str(out), "--delete", "0:10"]) == 2  # nothing left: one line, exit 2
    assert "--delete" in capsys.readouterr().err


def test_edit_cli_bad_input_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    good = make_motion(np.tile(_ROBOT.standing_q, (20, 1)), 50.0).save(tmp_path / "good.npz")
    other = Motion(t=np.arange(3) / 50, q=np.zeros((3, 2)), joint_names=("a", "b"), fps=50, robot="op3")
    other_path = other.save(tmp_path / "op3.npz")
    (tmp_path / "corrupt.npz").write_bytes(b"PK\x03\x04 not really a zip")
    np.savez(tmp_path / "notmotion.npz", x=np.zeros(3))
    (tmp_path / "text.npz").write_text("hello")
    with np.load(good) as z:
        arrays = {k: z[k] for k in z.files}
    np.savez(tmp_path / "badmeta.npz", **{**arrays, "meta": np.array("{not json")})
    out = str(tmp_path / "o.npz")
    cases = [
        (["edit", str(good), "-o", out, "--concat", str(other_path)], "op3"),
        (["edit", str(tmp_path / "corrupt.npz"), "-o", out, "--mirror"], "corrupt.npz"),
        (["edit", str(tmp_path / "notmotion.npz"), "-o", out, "--mirror"], "notmotion.npz"),
        (["edit", str(tmp_path / "text.npz"), "-o", out, "--mirror"], "text.npz"),
        (["edit", str(tmp_path / "badmeta.npz"), "-o", out, "--mirror"], "badmeta.npz"),
        (["edit", str(good), "-o", out, "--trim", "3:1"], "--trim"),
        (["edit", str(good), "-o", out, "--speed", "-2"], "--speed"),
        (["edit", str(good), "-o", out, "--keyframe", "0.1", "nope=3"], "nope"),
        (["edit", str(good), "-o", out, "--blend", "0.3"], "--blend"),
        (["edit", str(good), "-o", str(tmp_path / "o.txt"), "--mirror"], "-o"),
    ]
    for argv, name in cases:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and name in err, (argv, err)
    assert not Path(out).exists()
