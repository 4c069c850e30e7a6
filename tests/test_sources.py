"""The readers: every shared recording loads with sane geometry, and broken files fail on the right line."""

from __future__ import annotations

import re
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from kinemimic.errors import InputFormatError
from kinemimic.skeleton import INFERRED, NOT_TRACKED, TRACKED, Joint, SkeletonSequence
from kinemimic.sources import (
    FORMATS,
    bvh,
    detect_format,
    load,
    load_segments,
    msr_action3d,
    msrc12,
    split_segments,
    utkinect,
)

J = Joint


# ------------------------------------------------------------------------------------------------------------
# Fixtures and helpers.


@pytest.fixture(scope="module")
def data(shared: Path) -> Path:
    return shared / "data"


@pytest.fixture(scope="module")
def msrc_seqs(data: Path) -> dict[str, SkeletonSequence]:
    files = sorted((data / "msrc12").glob("*.csv"))
    assert len(files) == 24
    return {f.stem: msrc12.load(f) for f in files}


@pytest.fixture(scope="module")
def utk_seqs(data: Path) -> dict[str, SkeletonSequence]:
    files = sorted((data / "utkinect").glob("joints_*.txt"))
    assert len(files) == 20
    return {utkinect.sequence_key(f): utkinect.load(f) for f in files}


@pytest.fixture(scope="module")
def msr_seqs(data: Path) -> dict[str, SkeletonSequence]:
    files = sorted((data / "msr-action3d").glob("*_skeleton3D.txt"))
    assert len(files) == 270
    return {f.name[: len("a01_s01_e01")]: msr_action3d.load(f) for f in files}


@pytest.fixture(scope="module")
def bvh_seq(data: Path) -> SkeletonSequence:
    return bvh.load(data / "bvh" / "test_mocapbank.bvh")


def _tracked_positions(seqs: dict[str, SkeletonSequence]) -> np.ndarray:
    return np.concatenate([s.only_tracked().positions for s in seqs.values()])


def _check_geometry(p: np.ndarray, frac: float = 0.95) -> None:
    """Human geometry in the camera frame, for positions (T, 20, 3) of tracked frames."""
    assert np.isfinite(p).all()
    width = np.linalg.norm(p[:, J.SHOULDER_LEFT] - p[:, J.SHOULDER_RIGHT], axis=1)
    assert 0.2 < np.median(width) < 0.6
    assert np.mean(p[:, J.HEAD, 1] > p[:, J.HIP_CENTER, 1]) > frac
    assert np.mean(p[:, J.SHOULDER_LEFT, 0] < p[:, J.SHOULDER_RIGHT, 0]) > frac
    assert 0.5 < np.median(p[:, J.HIP_CENTER, 2]) < 5.0  # in front of the sensor


def _forward(p: np.ndarray) -> np.ndarray:
    """The person's forward (ShoulderLeft - ShoulderRight) x up, (T, 3), up = HipCenter -> Head."""
    return np.cross(p[:, J.SHOULDER_LEFT] - p[:, J.SHOULDER_RIGHT], p[:, J.HEAD] - p[:, J.HIP_CENTER])


def _raw_lines(path: Path) -> list[bytes]:
    """The file's lines with their endings, so that a rewritten file keeps its line numbers."""
    return path.read_bytes().splitlines(keepends=True)


def _corrupt(src: Path, dst: Path, lineno: int, how: str) -> Path:
    """Write ``src`` to ``dst`` with line ``lineno`` (1-based) broken in the way ``how`` names."""
    lines = _raw_lines(src)
    raw = lines[lineno - 1]
    body = raw.rstrip(b"\r\n")
    ending = raw[len(body) :]
    tokens = body.split()
    if how == "truncate":
        body = body[: len(body) // 2].rstrip()
        if len(body.split()) == len(tokens):  # pragma: no cover - only for one-token lines
            body = b""
    elif how == "drop_column":
        body = b" ".join(tokens[:-1])
    elif how == "extra_column":
        body = body + b" 0.5"
    elif how in ("nan", "inf", "-inf", "abc", "1.2.3"):
        tokens[len(tokens) // 2] = how.encode()
        body = b" ".join(tokens)
    elif how == "nul":
        body = body[:5] + b"\x00\x00" + body[5:]
    elif how == "not_utf8":
        body = body[:5] + b"\xff\xfe\x80" + body[5:]
    elif how == "blank":
        body = b""
    else:  # pragma: no cover
        raise ValueError(how)
    lines[lineno - 1] = body + ending
    dst.write_bytes(b"".join(lines))
    return dst


BREAKAGES = (
    "truncate",
    "drop_column",
    "extra_column",
    "nan",
    "inf",
    "-inf",
    "abc",
    "1.2.3",
    "nul",
    "not_utf8",
    "blank",
)


def _expect_line(call, path: Path, line: int | None, reason: str | None = None) -> InputFormatError:
    with pytest.raises(InputFormatError) as info:
        call(path)
    err = info.value
    assert err.path == str(path)
    assert err.line == line, f"{err} (expected line {line})"
    if reason is not None:
        assert re.search(reason, err.reason), err.reason
    return err


# ------------------------------------------------------------------------------------------------------------
# Format detection and dispatch.


def test_formats_tuple() -> None:
    assert FORMATS == ("msrc12", "utkinect", "msr_action3d", "bvh", "ntu_rgbd", "nw_ucla")


def test_detect_format_from_content(data: Path, tmp_path: Path) -> None:
    cases = {
        data / "msrc12" / "P1_2_3_p08.csv": "msrc12",
        data / "utkinect" / "joints_s01_e01.txt": "utkinect",
        data / "msr-action3d" / "a01_s01_e01_skeleton3D.txt": "msr_action3d",
        data / "bvh" / "test_mocapbank.bvh": "bvh",
    }
    for path, fmt in cases.items():
        assert detect_format(path) == fmt
        # The name does not matter: the same content under a misleading name is detected the same.
        renamed = tmp_path / f"recording_{fmt}.dat"
        renamed.write_bytes(path.read_bytes())
        assert detect_format(renamed) == fmt
        assert load(renamed).source["format"] == fmt


def test_detect_format_unknown(tmp_path: Path) -> None:
    p = tmp_path / "notes.csv"
    p.write_text("hello world\nthis is not a skeleton\n")
    _expect_line(detect_format, p, 1, "unknown format")
    q = tmp_path / "five.txt"
    q.write_text("1 2 3 4 5\n1 2 3 4 5\n")
    _expect_line(load, q, 1, "unknown format")
    with pytest.raises(InputFormatError, match="unknown format"):
        load(q, format="kinect2")


@pytest.mark.parametrize("fmt", [None, *FORMATS])
def test_missing_and_empty_files(tmp_path: Path, fmt: str | None) -> None:
    missing = tmp_path / "nothing_here.csv"
    err = _expect_line(lambda p: load(p, format=fmt), missing, None)
    assert err.reason == "no such file"
    empty = tmp_path / "empty.txt"
    empty.write_bytes(b"")
    _expect_line(lambda p: load(p, format=fmt), empty, None, "empty")
    blank = tmp_path / "blank.txt"
    blank.write_bytes(b"\r\n  \n\n")
    _expect_line(lambda p: load(p, format=fmt), blank, None, "empty")


def test_binary_file_named_on_first_line(tmp_path: Path) -> None:
    p = tmp_path / "junk.csv"
    p.write_bytes(bytes(range(256)) * 4)
    _expect_line(load, p, 1, "binary|UTF-8")


# ------------------------------------------------------------------------------------------------------------
# Malformed variants of real files: the error names the broken line.

# format -> (file under data/, a line to break: inside the data, past the first lines that detection reads)
REAL_LINE = {
    "msrc12": ("msrc12/P2_2_4A_p05.csv", 200),
    "utkinect": ("utkinect/joints_s01_e01.txt", 57),
    "msr_action3d": ("msr-action3d/a01_s01_e01_skeleton3D.txt", 45),
}


@pytest.mark.parametrize("how", BREAKAGES)
@pytest.mark.parametrize("fmt", sorted(REAL_LINE))
def test_malformed_table_line(data: Path, tmp_path: Path, fmt: str, how: str) -> None:
    rel, lineno = REAL_LINE[fmt]
    bad = _corrupt(data / rel, tmp_path / Path(rel).name, lineno, how)
    _expect_line(load, bad, lineno)  # format detected from the intact first lines
    _expect_line(lambda p: load(p, format=fmt), bad, lineno)


@pytest.mark.parametrize("how", ["truncate", "drop_column", "nan", "abc", "nul", "not_utf8"])
@pytest.mark.parametrize("fmt", sorted(REAL_LINE))
def test_malformed_first_and_last_line(data: Path, tmp_path: Path, fmt: str, how: str) -> None:
    rel, _ = REAL_LINE[fmt]
    n = len(_raw_lines(data / rel))
    last = _corrupt(data / rel, tmp_path / ("last_" + Path(rel).name), n, how)
    _expect_line(lambda p: load(p, format=fmt), last, n)
    first = _corrupt(data / rel, tmp_path / ("first_" + Path(rel).name), 1, how)
    _expect_line(lambda p: load(p, format=fmt), first, 1)
    _expect_line(load, first, 1)  # detection itself names line 1


def test_truncated_file_cut_inside_a_line(data: Path, tmp_path: Path) -> None:
    src = data / "msrc12" / "P2_2_4A_p05.csv"
    raw = src.read_bytes()
    cut = raw[: len(raw) - 300]  # the last line loses its end, without a line ending
    p = tmp_path / "cut.csv"
    p.write_bytes(cut)
    _expect_line(load, p, cut.count(b"\n") + 1, "expected 81 values")


def test_msr_action3d_missing_joint_line(data: Path, tmp_path: Path) -> None:
    src = data / "msr-action3d" / "a01_s01_e01_skeleton3D.txt"
    lines = _raw_lines(src)
    del lines[30]
    p = tmp_path / "a01_s01_e01_skeleton3D.txt"
    p.write_bytes(b"".join(lines))
    _expect_line(msr_action3d.load, p, len(lines), "ends inside frame")


def test_msr_action3d_confidence_out_of_range(data: Path, tmp_path: Path) -> None:
    src = data / "msr-action3d" / "a01_s01_e01_skeleton3D.txt"
    lines = _raw_lines(src)
    lines[22] = b"0.1 0.2 2.5 7.0\n"
    p = tmp_path / "conf.txt"
    p.write_bytes(b"".join(lines))
    _expect_line(msr_action3d.load, p, 23, "confidence")


def test_msrc12_timestamp_must_increase(data: Path, tmp_path: Path) -> None:
    src = data / "msrc12" / "P2_2_4A_p05.csv"
    lines = _raw_lines(src)
    lines[100] = lines[99]
    p = tmp_path / "dup.csv"
    p.write_bytes(b"".join(lines))
    _expect_line(msrc12.load, p, 101, "does not increase")


def test_utkinect_frame_id_going_back(data: Path, tmp_path: Path) -> None:
    src = data / "utkinect" / "joints_s01_e01.txt"
    lines = _raw_lines(src)
    lines[40], lines[41] = lines[41], lines[40]
    p = tmp_path / "joints_s01_e01.txt"
    p.write_bytes(b"".join(lines))
    _expect_line(utkinect.load, p, 42, "goes back")


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(line=st.integers(min_value=1, max_value=768), how=st.sampled_from(BREAKAGES))
def test_msrc12_any_broken_line_is_named(
    data: Path, tmp_path_factory: pytest.TempPathFactory, line: int, how: str
) -> None:
    src = data / "msrc12" / "P2_2_4A_p05.csv"
    bad = _corrupt(src, tmp_path_factory.mktemp("h") / "P2_2_4A_p05.csv", line, how)
    _expect_line(msrc12.load, bad, line)


# ------------------------------------------------------------------------------------------------------------
# MSRC-12.


def test_msrc12_all_files(msrc_seqs: dict[str, SkeletonSequence]) -> None:
    for name, seq in msrc_seqs.items():
        assert seq.source["format"] == "msrc12" and seq.source["fps"] == 30.0
        assert seq.t[0] == 0.0 and np.all(np.diff(seq.t) > 0)
        assert np.isfinite(seq.positions).all()
        # Leading rows with nobody tracked are kept with state 0; only_tracked drops them.
        assert not seq.tracked[0], name
        assert np.all(seq.state[~seq.tracked] == NOT_TRACKED)
        assert np.all(seq.positions[~seq.tracked] == 0.0)
        tracked = seq.only_tracked()
        assert 0.8 * len(seq) < len(tracked) < len(seq)
        assert np.all(tracked.state == TRACKED)
        # 30 Hz: median step 33 ms
        assert 0.030 < np.median(np.diff(seq.t)) < 0.036
    _check_geometry(_tracked_positions(msrc_seqs), frac=0.99)


def test_msrc12_marks_inside_recording(data: Path, msrc_seqs: dict[str, SkeletonSequence]) -> None:
    """The tick -> µs rule of the dataset's MATLAB loader puts every gesture mark inside its recording."""
    for name, seq in msrc_seqs.items():
        marks = seq.source["marks"]
        assert len(marks) >= 5, name
        ts = np.array([t for t, _ in marks])
        assert np.all(np.diff(ts) > 0)
        assert ts.min() > seq.t[0] + 1.0 and ts.max() < seq.t[-1] - 1.0, name
        # ... and inside the part where the person is tracked.
        tracked_t = seq.t[seq.tracked]
        assert tracked_t[0] <= ts.min() and ts.max() <= tracked_t[-1], name
        gesture = re.match(r"P\d_\d_(\d+)A?_p\d+", name).group(1)
        assert {tag for _, tag in marks} == {tag for _, tag in marks if tag.startswith(f"G{gesture} ")}
        # The other common QPC rate (100 ns ticks) would put the marks far outside the recording.
        ticks = [
            int(line.split(";")[0])
            for line in (data / "msrc12" / f"{name}.tagstream").read_text().splitlines()[1:]
            if line.strip()
        ]
        t100ns = (np.array(ticks) / 10 - seq.source["timestamp0_us"]) / 1e6
        assert np.all(np.abs(t100ns) > 3600)


def test_msrc12_tick_conversion() -> None:
    assert msrc12.ticks_to_us(49875) == 1000
    assert msrc12.ticks_to_us(364102731165) == round(364102731165 * 1000 / 49875)


def test_msrc12_reads_fast(data: Path) -> None:
    biggest = max((data / "msrc12").glob("*.csv"), key=lambda p: p.stat().st_size)
    t0 = time.perf_counter()
    msrc12.load(biggest)
    assert time.perf_counter() - t0 < 1.0


def test_msrc12_tagstream_errors(data: Path, tmp_path: Path) -> None:
    src = data / "msrc12" / "P2_2_4A_p05.csv"
    csv = tmp_path / "P2_2_4A_p05.csv"
    csv.write_bytes(src.read_bytes())
    tag = tmp_path / "P2_2_4A_p05.tagstream"
    good = (data / "msrc12" / "P2_2_4A_p05.tagstream").read_bytes().splitlines(keepends=True)
    for content, line in (
        (b"".join([b"Tick;Tag\r\n", *good[1:]]), 1),
        (b"".join([*good[:3], b"12x45;G4 Goggles\r\n", *good[3:]]), 4),
        (b"".join([*good[:2], b"1234;\r\n", *good[2:]]), 3),
    ):
        tag.write_bytes(content)
        with pytest.raises(InputFormatError) as info:
            msrc12.load(csv)
        assert info.value.path == str(tag) and info.value.line == line
    tag.unlink()
    assert msrc12.load(csv).source["marks"] == []  # no tagstream beside it: no marks


# ------------------------------------------------------------------------------------------------------------
# UTKinect.


def test_utkinect_all_files(data: Path, utk_seqs: dict[str, SkeletonSequence]) -> None:
    for key, seq in utk_seqs.items():
        ids = seq.source["frame_ids"]
        raw_ids = np.loadtxt(data / "utkinect" / f"joints_{key}.txt", usecols=0)
        assert np.array_equal(ids, np.unique(raw_ids))  # repeats dropped, order kept
        assert np.allclose(seq.t, ids / 30.0)
        assert np.isfinite(seq.positions).all() and np.all(seq.state == TRACKED)
        segs = seq.source["segments"]
        assert len(segs) == (9 if key == "s10_e02" else 10), key  # s10_e02 'carry' is NaN in actionLabel.txt
        for label, t0, t1 in segs:
            assert seq.t[0] <= t0 < t1 <= seq.t[-1] + 1e-9, (key, label)
    _check_geometry(_tracked_positions(utk_seqs), frac=0.99)


def test_utkinect_segments_from_ids(utk_seqs: dict[str, SkeletonSequence]) -> None:
    segs = utk_seqs["s01_e01"].source["segments"]
    assert segs[0] == ("walk", 252 / 30, 390 / 30)
    assert segs[-1] == ("clapHands", 2110 / 30, 2228 / 30)
    parts = split_segments(utk_seqs["s01_e01"])
    assert [label for label, _ in parts][:3] == ["walk", "sitDown", "standUp"]
    for _label, part in parts:
        assert len(part) >= 3


def test_utkinect_other_label_file_and_none(data: Path, tmp_path: Path) -> None:
    src = data / "utkinect" / "joints_s01_e02.txt"
    modified = utkinect.load(src, labels=data / "utkinect" / "actionLabel_modified.txt")
    assert modified.source["segments"][0] == ("walk", 154 / 30, 270 / 30)
    alone = tmp_path / "joints_s01_e02.txt"
    alone.write_bytes(src.read_bytes())
    seq = utkinect.load(alone)
    assert seq.source["segments"] == [] and seq.source["labels"] is None
    assert load_segments(alone)[0][0] == "joints_s01_e02"


def test_utkinect_bad_label_file(data: Path, tmp_path: Path) -> None:
    src = data / "utkinect" / "joints_s01_e01.txt"
    (tmp_path / "joints_s01_e01.txt").write_bytes(src.read_bytes())
    labels = tmp_path / "actionLabel.txt"
    labels.write_text("s01_e01\nwalk: 252 390\nsitDown 572 686\n")
    with pytest.raises(InputFormatError) as info:
        utkinect.load(tmp_path / "joints_s01_e01.txt")
    assert info.value.path == str(labels) and info.value.line == 3


def _utk_speeds(utk_seqs: dict[str, SkeletonSequence], rate: float) -> tuple[float, float, float]:
    """(median p95 hand speed in waveHands, the same in throw, median net walking speed), m/s, at ``rate``."""
    wave, throw, walk = [], [], []
    for seq in utk_seqs.values():
        ids = seq.source["frame_ids"]
        for label, t0, t1 in seq.source["segments"]:
            m = (seq.t >= t0) & (seq.t <= t1)
            p, t = seq.positions[m], ids[m] / rate
            if label in ("waveHands", "throw"):
                hands = p[:, [J.HAND_LEFT, J.HAND_RIGHT]]
                v = np.linalg.norm(np.diff(hands, axis=0), axis=-1) / np.diff(t)[:, None]
                (wave if label == "waveHands" else throw).append(np.percentile(v, 95))
            elif label == "walk":
                d = p[-1, J.HIP_CENTER, [0, 2]] - p[0, J.HIP_CENTER, [0, 2]]
                walk.append(np.linalg.norm(d) / (t[-1] - t[0]))
    return float(np.median(wave)), float(np.median(throw)), float(np.median(walk))


def test_utkinect_30hz_ids_give_plausible_speeds(utk_seqs: dict[str, SkeletonSequence]) -> None:
    """Frame ids at 30 per second give human speeds; a rate 2x lower or 4x higher does not.

    Plausible: the 95th-percentile hand speed while waving or throwing under 5 m/s, and walking faster than
    0.25 m/s. At 30 ids/s: wave 2.3, throw 1.5, walk 0.33 m/s. At 15 ids/s the walk is a 0.16 m/s shuffle;
    at 120 ids/s the hands wave at 9 m/s. The bounds bracket the rate to about 23-64 ids/s.
    """
    wave, throw, walk = _utk_speeds(utk_seqs, 30.0)
    assert wave < 5.0 and throw < 5.0 and walk > 0.25
    assert 1.0 < wave < 4.0 and 0.5 < throw < 3.0 and walk < 1.0
    assert _utk_speeds(utk_seqs, 15.0)[2] < 0.25
    assert _utk_speeds(utk_seqs, 120.0)[0] > 5.0
    assert all(np.all(np.diff(s.source["frame_ids"]) % 2 == 0) for s in utk_seqs.values())  # see the docstring


# ------------------------------------------------------------------------------------------------------------
# MSR Action3D: joint order, axes, state.


def test_msr_all_files(msr_seqs: dict[str, SkeletonSequence]) -> None:
    n_zero = 0
    for seq in msr_seqs.values():
        assert seq.source["fps"] == 15.0 and np.allclose(np.diff(seq.t), 1 / 15)
        assert np.isfinite(seq.positions).all()
        empty = ~np.any(seq.positions != 0, axis=(1, 2))
        assert np.all(seq.state[empty] == NOT_TRACKED) and not seq.tracked[empty].any()
        n_zero += int(empty.sum())
    assert n_zero == 163
    _check_geometry(_tracked_positions(msr_seqs), frac=0.95)


def test_msr_state_from_confidence(msr_seqs: dict[str, SkeletonSequence]) -> None:
    for seq in list(msr_seqs.values())[::10]:
        conf = seq.source["confidence"]
        present = np.any(seq.positions != 0, axis=2)
        assert np.all(seq.state[present & (conf >= 0.5)] == TRACKED)
        assert np.all(seq.state[present & (conf < 0.5)] == INFERRED)
        assert np.all(seq.state[~present] == NOT_TRACKED)


def test_msr_joint_heights_in_order(msr_seqs: dict[str, SkeletonSequence]) -> None:
    y = np.median(_tracked_positions(msr_seqs)[..., 1], axis=0)
    chain = [
        J.HEAD,
        J.SHOULDER_CENTER,
        J.SHOULDER_LEFT,
        J.SPINE,
        J.HIP_CENTER,
        J.KNEE_LEFT,
        J.ANKLE_LEFT,
        J.FOOT_LEFT,
    ]
    assert np.all(np.diff(y[chain]) < 0), y[chain]
    for left in (J.SHOULDER_LEFT, J.HIP_LEFT, J.KNEE_LEFT, J.ANKLE_LEFT, J.FOOT_LEFT):
        right = J[left.name.replace("LEFT", "RIGHT")]
        assert abs(y[left] - y[right]) < 0.03
    assert y[J.ELBOW_LEFT] > y[J.WRIST_LEFT] > y[J.HAND_LEFT]


def test_msr_bones_are_rigid(msr_seqs: dict[str, SkeletonSequence]) -> None:
    """Under the mapping, limb bones keep their length (a wrong order would join joints that move apart)."""
    p = _tracked_positions(msr_seqs)
    for a, b, lo, hi in [
        (J.SHOULDER_LEFT, J.ELBOW_LEFT, 0.2, 0.35),
        (J.ELBOW_RIGHT, J.WRIST_RIGHT, 0.2, 0.35),
        (J.HIP_LEFT, J.KNEE_LEFT, 0.35, 0.65),
        (J.KNEE_RIGHT, J.ANKLE_RIGHT, 0.3, 0.5),
        (J.WRIST_LEFT, J.HAND_LEFT, 0.03, 0.12),
    ]:
        length = np.linalg.norm(p[:, a] - p[:, b], axis=1)
        med = np.median(length)
        assert lo < med < hi, (a.name, b.name, med)
        assert (np.percentile(length, 75) - np.percentile(length, 25)) / med < 0.15


def _per_action(msr_seqs: dict[str, SkeletonSequence], action: str, fn) -> np.ndarray:
    return np.array([fn(s.only_tracked().positions) for k, s in msr_seqs.items() if k.startswith(action)])


def test_msr_right_arm_waves_in_a01_and_a02(msr_seqs: dict[str, SkeletonSequence]) -> None:
    """Subjects used the right arm: after the mapping the moving hand is HandRight (and on the right)."""
    r = _per_action(msr_seqs, "a01", lambda p: (np.ptp(p[:, J.HAND_RIGHT, 1]), np.ptp(p[:, J.HAND_LEFT, 1])))
    assert len(r) == 12 and np.mean(r[:, 0] > r[:, 1]) >= 11 / 12  # a01_s02_e02 is garbled (see the reader)
    assert np.median(r[:, 0]) > 0.8 and np.median(r[:, 1]) < 0.2
    r = _per_action(msr_seqs, "a02", lambda p: (np.ptp(p[:, J.HAND_RIGHT, 0]), np.ptp(p[:, J.HAND_LEFT, 0])))
    assert np.mean(r[:, 0] > 2 * r[:, 1]) >= 0.9


def test_msr_right_leg_kicks_toward_sensor_in_a14(msr_seqs: dict[str, SkeletonSequence]) -> None:
    def reach(p: np.ndarray, ankle: Joint) -> float:
        rel = p[:, ankle, 2] - p[:, J.HIP_CENTER, 2]
        return float(np.median(rel) - rel.min())  # how far it comes toward the sensor (-z)

    r = _per_action(msr_seqs, "a14", lambda p: (reach(p, J.ANKLE_RIGHT), reach(p, J.ANKLE_LEFT)))
    assert len(r) == 15 and np.mean(r[:, 0] > 2 * r[:, 1]) >= 0.75
    assert np.median(r[:, 0]) > 0.5


def test_msr_axes_kinect_camera_frame(msr_seqs: dict[str, SkeletonSequence]) -> None:
    """y up, z away from the sensor, left shoulder at smaller x, and right-handed (no mirror image)."""
    p = _tracked_positions(msr_seqs)
    feet_y = np.maximum(p[:, J.FOOT_LEFT, 1], p[:, J.FOOT_RIGHT, 1])
    assert np.mean(p[:, J.HEAD, 1] > feet_y) > 0.99
    assert np.mean(p[:, J.SHOULDER_LEFT, 0] < p[:, J.SHOULDER_RIGHT, 0]) > 0.95
    for foot, ankle in ((J.FOOT_LEFT, J.ANKLE_LEFT), (J.FOOT_RIGHT, J.ANKLE_RIGHT)):
        assert np.mean(p[:, foot, 2] - p[:, ankle, 2] < 0) > 0.85  # toes toward the sensor
    assert np.mean(_forward(p)[:, 2] < 0) > 0.95  # the person faces the sensor: right-handed labels
    assert np.linalg.det(msr_action3d.R_CAM_MSR) == 1.0


# ------------------------------------------------------------------------------------------------------------
# BVH.


def test_bvh_test_file(data: Path, bvh_seq: SkeletonSequence) -> None:
    parsed = bvh.read_bvh(data / "bvh" / "test_mocapbank.bvh")
    assert sum(not e for e in parsed.is_end) == 19 and parsed.n_frames == 455
    assert len(bvh_seq) == 455 and bvh_seq.fps == 30.0
    assert np.allclose(np.diff(bvh_seq.t), 0.033333)
    assert bvh_seq.source["unit"] == "cm" and bvh_seq.source["scale"] == 0.01
    assert np.isfinite(bvh_seq.positions).all() and bvh_seq.tracked.all()
    m = bvh_seq.source["joint_map"]
    assert m["SHOULDER_LEFT"] == "LeftShoulder" and m["ELBOW_RIGHT"] == "RightElbow" and m["HIP_LEFT"] == "LeftHip"
    for j in (J.HAND_LEFT, J.HAND_RIGHT, J.FOOT_LEFT, J.FOOT_RIGHT):
        assert m[j.name] == "synthesised" and np.all(bvh_seq.state[:, j] == INFERRED)
    assert np.all(bvh_seq.state[:, J.WRIST_LEFT] == TRACKED)
    _check_geometry(bvh_seq.positions, frac=0.999)


def test_bvh_camera_frame(bvh_seq: SkeletonSequence) -> None:
    """Left shoulder at the smaller x, y up, and the figure facing the sensor (forward along -z)."""
    p = bvh_seq.positions
    assert np.all(p[:, J.SHOULDER_LEFT, 0] < p[:, J.SHOULDER_RIGHT, 0])
    assert np.all(p[:, J.HEAD, 1] > p[:, J.HIP_CENTER, 1])
    assert np.all(p[:, J.HIP_CENTER, 1] > np.maximum(p[:, J.ANKLE_LEFT, 1], p[:, J.ANKLE_RIGHT, 1]))
    assert np.all(_forward(p)[:, 2] < 0)
    assert np.all(p[:, J.FOOT_LEFT, 2] < p[:, J.ANKLE_LEFT, 2])
    assert np.linalg.det(bvh_seq.source["R_cam_bvh"]) == pytest.approx(1.0)
    assert p[0, J.HIP_CENTER, 2] == pytest.approx(2.5) and p[0, J.HIP_CENTER, 0] == pytest.approx(0.0)
    # A bend/crouch: the hips go down and come back.
    hy = p[:, J.HIP_CENTER, 1]
    assert hy.max() - hy.min() > 0.3


def test_bvh_explicit_scale(data: Path, bvh_seq: SkeletonSequence) -> None:
    inches = bvh.load(data / "bvh" / "test_mocapbank.bvh", scale=0.0254)
    w_cm = np.linalg.norm(bvh_seq.positions[:, J.ELBOW_LEFT] - bvh_seq.positions[:, J.SHOULDER_LEFT], axis=1)
    w_in = np.linalg.norm(inches.positions[:, J.ELBOW_LEFT] - inches.positions[:, J.SHOULDER_LEFT], axis=1)
    assert np.allclose(w_in, w_cm * 2.54)


def _write_bvh(path: Path, channels: str, frames: list[str], frame_time: str = "0.05") -> Path:
    """A small figure facing +z: hips, chest up, left/right arm to +x/-x, legs down, toes forward."""
    text = (
        f"""HIERARCHY
ROOT Hips
{{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition {channels}
  JOINT Spine
  {{
    OFFSET 0 20 0
    CHANNELS 3 {channels}
    JOINT Neck
    {{
      OFFSET 0 30 0
      CHANNELS 3 {channels}
      JOINT Head
      {{
        OFFSET 0 10 0
        CHANNELS 3 {channels}
        End Site
        {{
          OFFSET 0 15 0
        }}
      }}
    }}
    JOINT LeftArm
    {{
      OFFSET 10 30 0
      CHANNELS 3 {channels}
      JOINT LeftForeArm
      {{
        OFFSET 30 0 0
        CHANNELS 3 {channels}
        JOINT LeftHand
        {{
          OFFSET 25 0 0
          CHANNELS 3 {channels}
          End Site
          {{
            OFFSET 15 0 0
          }}
        }}
      }}
    }}
    JOINT RightArm
    {{
      OFFSET -10 30 0
      CHANNELS 3 {channels}
      JOINT RightForeArm
      {{
        OFFSET -30 0 0
        CHANNELS 3 {channels}
        JOINT RightHand
        {{
          OFFSET -25 0 0
          CHANNELS 3 {channels}
          End Site
          {{
            OFFSET -15 0 0
          }}
        }}
      }}
    }}
  }}
  JOINT LeftUpLeg
  {{
    OFFSET 10 0 0
    CHANNELS 3 {channels}
    JOINT LeftLeg
    {{
      OFFSET 0 -45 0
      CHANNELS 3 {channels}
      JOINT LeftFoot
      {{
        OFFSET 0 -45 0
        CHANNELS 3 {channels}
        JOINT LeftToeBase
        {{
          OFFSET 0 -5 12
          CHANNELS 3 {channels}
          End Site
          {{
            OFFSET 0 0 5
          }}
        }}
      }}
    }}
  }}
  JOINT RightUpLeg
  {{
    OFFSET -10 0 0
    CHANNELS 3 {channels}
    JOINT RightLeg
    {{
      OFFSET 0 -45 0
      CHANNELS 3 {channels}
      JOINT RightFoot
      {{
        OFFSET 0 -45 0
        CHANNELS 3 {channels}
        JOINT RightToeBase
        {{
          OFFSET 0 -5 12
          CHANNELS 3 {channels}
          End Site
          {{
            OFFSET 0 0 5
          }}
        }}
      }}
    }}
  }}
}}
MOTION
Frames: {len(frames)}
Frame Time: {frame_time}
"""
        + "\n".join(frames)
        + "\n"
    )
    path.write_text(text)
    return path


def _frame(root: tuple[float, ...] = (0, 100, 0, 0, 0, 0), **joint_rot: tuple[float, float, float]) -> str:
    names = [
        "Hips",
        "Spine",
        "Neck",
        "Head",
        "LeftArm",
        "LeftForeArm",
        "LeftHand",
        "RightArm",
        "RightForeArm",
        "RightHand",
        "LeftUpLeg",
        "LeftLeg",
        "LeftFoot",
        "LeftToeBase",
        "RightUpLeg",
        "RightLeg",
        "RightFoot",
        "RightToeBase",
    ]
    values = list(root)
    for n in names[1:]:
        values += list(joint_rot.get(n, (0.0, 0.0, 0.0)))
    return " ".join(f"{v:g}" for v in values)


def test_bvh_forward_kinematics_and_channel_order(tmp_path: Path) -> None:
    # Elbow bent 90 degrees about the figure's up axis (y): the forearm turns from +x to -z (toward its back).
    f = _write_bvh(tmp_path / "zxy.bvh", "Zrotation Xrotation Yrotation", [_frame(), _frame(LeftForeArm=(0, 0, 90))])
    world = bvh.read_bvh(f).world_positions()
    names = bvh.read_bvh(f).names
    hand = names.index("LeftHand")
    assert np.allclose(world[0, hand], [10 + 30 + 25, 100 + 50, 0])
    assert np.allclose(world[1, hand], [10 + 30, 100 + 50, -25])
    # Order matters: 90 about Z then 90 about X (ZXY) differs from X then Z (XZY) for the same values.
    zx = _write_bvh(tmp_path / "zx.bvh", "Zrotation Xrotation Yrotation", [_frame(LeftArm=(90, 90, 0))])
    xz = _write_bvh(tmp_path / "xz.bvh", "Xrotation Zrotation Yrotation", [_frame(LeftArm=(90, 90, 0))])
    p_zx = bvh.read_bvh(zx).world_positions()[0, hand]
    p_xz = bvh.read_bvh(xz).world_positions()[0, hand]
    shoulder_to_hand = 55.0
    # R = Rz(90) Rx(90): local +x -> Rz(90) (1,0,0) = (0,1,0)
    # R = Rx(90) Rz(90): local +x -> Rx(90) (0,1,0) = (0,0,1)
    assert np.allclose(p_zx - [10, 150, 0], [0, shoulder_to_hand, 0])
    assert np.allclose(p_xz - [10, 150, 0], [0, 0, shoulder_to_hand])


def test_bvh_facing_and_translation(tmp_path: Path) -> None:
    # The root turned 90 degrees about y: the figure faces +x. The reader still turns it to face the sensor.
    turned = _write_bvh(
        tmp_path / "turned.bvh",
        "Zrotation Xrotation Yrotation",
        [_frame(root=(50, 100, -20, 0, 0, 90)), _frame(root=(60, 100, -20, 0, 0, 90))],
    )
    seq = bvh.load(turned, distance=3.0, sensor_height=1.0)
    p = seq.positions
    assert seq.source["unit"] == "cm"
    assert np.all(p[:, J.SHOULDER_LEFT, 0] < p[:, J.SHOULDER_RIGHT, 0])
    assert np.all(_forward(p)[:, 2] < 0)
    # The hips are 0.95 m above the lowest point (the toe tips), which sits sensor_height below the sensor.
    assert p[0, J.HIP_CENTER] == pytest.approx([0.0, 0.95 - 1.0, 3.0])
    # The root moved 10 cm along world +x, the way this figure faces: toward the sensor.
    assert p[1, J.HIP_CENTER] - p[0, J.HIP_CENTER] == pytest.approx([0.0, 0.0, -0.10])
    # CMU-style names: LeftHand is the wrist (the hand is synthesised), LeftFoot the ankle, LeftToeBase the
    # foot.
    m = seq.source["joint_map"]
    assert m["WRIST_LEFT"] == "LeftHand" and m["ANKLE_RIGHT"] == "RightFoot" and m["FOOT_RIGHT"] == "RightToeBase"
    assert m["SHOULDER_LEFT"] == "LeftArm" and m["KNEE_LEFT"] == "LeftLeg" and m["HIP_LEFT"] == "LeftUpLeg"
    assert np.all(seq.state[:, J.HAND_LEFT] == INFERRED) and np.all(seq.state[:, J.FOOT_RIGHT] == TRACKED)
    hand = np.linalg.norm(p[:, J.HAND_LEFT] - p[:, J.WRIST_LEFT], axis=1)
    assert hand == pytest.approx(0.075)


def test_bvh_units_guess(tmp_path: Path) -> None:
    for unit, factor in (("in", 1 / 2.54), ("m", 0.01), ("mm", 10.0)):
        text = _write_bvh(tmp_path / "cm.bvh", "Zrotation Xrotation Yrotation", [_frame()]).read_text()

        def scale_offset(m: re.Match[str], factor: float = factor) -> str:
            return "OFFSET " + " ".join(f"{float(v) * factor:g}" for v in m.groups())

        scaled = re.sub(r"OFFSET (\S+) (\S+) (\S+)", scale_offset, text)
        p = tmp_path / f"{unit}.bvh"
        p.write_text(scaled)
        assert bvh.guess_scale(bvh.read_bvh(p))[1] == unit


def test_bvh_malformed(data: Path, tmp_path: Path) -> None:
    src = data / "bvh" / "test_mocapbank.bvh"
    parsed = bvh.read_bvh(src)
    first_frame = parsed.motion_line  # 1-based line of frame 1
    for how in BREAKAGES:
        line = first_frame + 100
        bad = _corrupt(src, tmp_path / f"{how}.bvh", line, how)
        if how == "blank":
            _expect_line(load, bad, line, "blank")
        else:
            _expect_line(load, bad, line)
    lines = _raw_lines(src)
    # Fewer frames than declared: the file ends early (named at its last line).
    short = tmp_path / "short.bvh"
    short.write_bytes(b"".join(lines[:-5]))
    _expect_line(bvh.load, short, len(lines) - 5, "ends after 450 of the 455")
    long = tmp_path / "long.bvh"
    long.write_bytes(b"".join(lines + [lines[-1]]))
    _expect_line(bvh.load, long, len(lines) + 1, "more frame lines")
    # Hierarchy errors name their line.
    text = src.read_text()
    for old, new, reason in (
        ("OFFSET -0.1728 10.2870 0.1254", "OFFSET -0.1728 ten 0.1254", "not a number"),
        (
            "CHANNELS 3 Zrotation Xrotation Yrotation",
            "CHANNELS 3 Zrotation Xrotation Wobble",
            "unknown channel",
        ),
        ("Frame Time:\t0.033333", "Frame Time:\tfast", "Frame Time"),
    ):
        bad = tmp_path / "h.bvh"
        bad.write_text(text.replace(old, new, 1))
        expected = next(i for i, ln in enumerate(text.splitlines(), start=1) if old in ln)
        _expect_line(bvh.load, bad, expected, reason)
    no_motion = tmp_path / "nomotion.bvh"
    no_motion.write_text(text.split("MOTION")[0])
    _expect_line(bvh.load, no_motion, None, "MOTION")


def test_bvh_reads_fast(data: Path) -> None:
    t0 = time.perf_counter()
    bvh.load(data / "bvh" / "test_mocapbank.bvh")
    assert time.perf_counter() - t0 < 1.0


def test_resampled_interpolates_between_the_recorded_frames() -> None:
    """A body moving at constant velocity, recorded at irregular times with an untracked frame: resampled to
    50 Hz, every frame lies on the line at its own time, spans the tracked frames, and says its new rate."""
    t = np.array([0.0, 0.2, 0.3, 0.5, 0.9, 1.0])
    v = np.linspace(-1.0, 1.0, 60).reshape(20, 3)
    pos = np.array([v * ti + 0.5 for ti in t])
    state = np.full((len(t), 20), TRACKED, np.int8)
    state[-1] = NOT_TRACKED
    seq = SkeletonSequence(t, pos, state, {"fps": 5.0})
    r = seq.resampled(50.0)
    assert r.fps == 50.0
    assert np.allclose(np.diff(r.t), 0.02)
    assert r.t[0] == 0.0 and abs(r.t[-1] - 0.9) < 1e-9
    assert np.allclose(r.positions, v[None] * r.t[:, None, None] + 0.5)
    assert r.tracked.all()
    with pytest.raises(ValueError, match="rate_hz"):
        seq.resampled(0.0)
