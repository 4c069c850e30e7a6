"""The NTU RGB+D (Kinect v2) and N-UCLA readers on their real samples: sides, axes, finite frames, bad input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from kinemimic.errors import ConfigError, InputFormatError
from kinemimic.skeleton import Joint
from kinemimic.sources import detect_format, load
from kinemimic.sources.joint_map import KINECT_V2, KINECT_V2_NAMES

J = Joint


@pytest.fixture(scope="module")
def ntu(shared: Path) -> Path:
    d = shared / "data" / "ntu-rgbd"
    if not d.is_dir():
        pytest.skip("no NTU RGB+D samples in the shared folder")
    return d


@pytest.fixture(scope="module")
def ucla(shared: Path) -> Path:
    d = shared / "data" / "nw-ucla"
    if not d.is_dir():
        pytest.skip("no N-UCLA samples in the shared folder")
    return d


def _facing_sensor(p: np.ndarray) -> float:
    """Fraction of frames whose forward, (ShoulderLeft - ShoulderRight) x (HipCenter -> Head), has z < 0."""
    fw = np.cross(p[:, J.SHOULDER_LEFT] - p[:, J.SHOULDER_RIGHT], p[:, J.HEAD] - p[:, J.HIP_CENTER])
    return float(np.mean(fw[:, 2] < 0))


def test_v2_table_names_the_v1_joints() -> None:
    names = [KINECT_V2_NAMES[i] for i in KINECT_V2]
    assert names[J.HIP_CENTER] == "SpineBase" and names[J.SHOULDER_CENTER] == "SpineShoulder"
    assert names[J.SPINE] == "SpineMid"
    assert not {"Neck", "HandTipLeft", "ThumbLeft", "HandTipRight", "ThumbRight"} & set(names)
    assert names[J.HAND_RIGHT] == "HandRight" and names[J.FOOT_LEFT] == "FootLeft"


def test_ntu_handshake_right_hands_meet(ntu: Path) -> None:
    f = ntu / "S001C003P008R002A058.skeleton"
    assert detect_format(f) == "ntu_rgbd"
    a, b = load(f, body=0), load(f, body=1)
    assert a.body_id != b.body_id and {a.body_id, b.body_id} == set(a.source["bodies"])
    assert a.body_id > 2**56  # the 17-digit ids survive as integers
    for s in (a, b):
        p = s.positions
        assert np.isfinite(p).all() and s.tracked.all()
        assert np.mean(p[:, J.SHOULDER_LEFT, 0] < p[:, J.SHOULDER_RIGHT, 0]) > 0.95
        assert _facing_sensor(p) > 0.95
        assert np.all(p[:, J.HEAD, 1] > p[:, J.HIP_CENTER, 1])
    pa, pb = a.positions, b.positions

    def closest(ja: Joint, jb: Joint) -> float:
        return float(np.linalg.norm(pa[:, ja] - pb[:, jb], axis=1).min())

    # A handshake is done with the right hands: they meet, no other pair of hands comes near.
    assert closest(J.HAND_RIGHT, J.HAND_RIGHT) < 0.1
    assert min(closest(J.HAND_LEFT, J.HAND_LEFT), closest(J.HAND_LEFT, J.HAND_RIGHT)) > 0.3
    assert closest(J.HAND_RIGHT, J.HAND_LEFT) > 0.3
    # by id as well as by index; the default picks one of the two
    assert load(f, body=b.body_id).body_id == b.body_id
    assert load(f).body_id in (a.body_id, b.body_id)
    with pytest.raises(ConfigError, match="--body"):
        load(f, body=5)


def test_ntu_single_person(ntu: Path) -> None:
    s = load(ntu / "S001C001P001R001A011.skeleton")
    assert len(s) == 82 and s.source["selected_by"] == "only" and s.fps == pytest.approx(30.0)
    assert np.isfinite(s.positions).all()
    assert _facing_sensor(s.positions) > 0.95
    assert 3.0 < np.median(s.positions[:, J.HIP_CENTER, 2]) < 4.5  # metres from the sensor
    assert (s.state == 1).any() and (s.state == 2).any()  # the file's tracking states are kept


def test_ucla_all_samples_and_picking_hand(ucla: Path) -> None:
    files = sorted(ucla.glob("*.json"))
    assert len(files) >= 90
    lower_right = []
    facing = []
    for f in files:
        assert detect_format(f) == "nw_ucla"
        s = load(f)
        p = s.positions
        assert np.isfinite(p).all() and len(s) > 0
        assert s.source["action"].startswith(f.name[:3])  # the label numbering matches the file name
        assert np.mean(p[:, J.HEAD, 1] > p[:, J.FOOT_LEFT, 1]) > 0.95
        facing.append(_facing_sensor(p) * len(s))
        if f.name.startswith("a01"):  # pick up with one hand: the right hand goes down to the floor
            rel = p[:, :, 1] - p[:, [J.HIP_CENTER], 1]
            lower_right.append(rel[:, J.HAND_RIGHT].min() < rel[:, J.HAND_LEFT].min())
    assert len(lower_right) >= 8 and sum(lower_right) >= len(lower_right) - 1
    # facing the sensor in nearly every frame over all files (walk around turns away for a while)
    assert sum(facing) / sum(len(load(f)) for f in files) > 0.95


def _ntu_lines(ntu: Path) -> list[str]:
    return (ntu / "S001C001P001R001A011.skeleton").read_text().splitlines()


@pytest.mark.parametrize(
    ("edit", "line", "match"),
    [
        (lambda L: L[:40], 40, "truncated"),  # cut inside a body
        (lambda L: L[:4] + [" ".join(["abc", *L[4].split()[1:]])] + L[5:], 5, "not a number"),
        (lambda L: L[:3] + ["24"] + L[4:], 4, "25"),
        (lambda L: L[:4] + [L[4].rsplit(" ", 1)[0] + " 7"] + L[5:], 5, "tracking state"),
        (lambda L: L[:2] + ["xyz 0 1 1 1 1 0 0.1 0.1 2"] + L[3:], 3, "body id"),
        (lambda L: ["eighty"] + L[1:], 1, "not an integer"),
        (lambda L: L + ["1 2 3"], -1, "after the"),  # -1: the added last line
    ],
)
def test_ntu_malformed(ntu: Path, tmp_path: Path, edit, line, match) -> None:  # type: ignore[no-untyped-def]
    lines = edit(_ntu_lines(ntu))
    bad = tmp_path / "bad.skeleton"
    bad.write_text("\n".join(lines) + "\n")
    line = len(lines) if line == -1 else line
    with pytest.raises(InputFormatError, match=match) as e:
        load(bad, format="ntu_rgbd")
    assert e.value.line == line and e.value.path == str(bad)


@pytest.mark.parametrize(
    ("mutate", "match"),
    [
        (lambda d: d["skeletons"][3].pop(), "skeletons\\[3\\]: expected 20 joints"),
        (lambda d: d["skeletons"][2][5].__setitem__(1, "x"), "skeletons\\[2\\]\\[5\\]"),
        (lambda d: d.pop("skeletons"), "no 'skeletons'"),
        (lambda d: d.__setitem__("label", "one"), "label"),
    ],
)
def test_ucla_malformed(ucla: Path, tmp_path: Path, mutate, match) -> None:  # type: ignore[no-untyped-def]
    d = json.loads((ucla / "a01_s01_e00_v02.json").read_text())
    mutate(d)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(d))
    with pytest.raises(InputFormatError, match=match) as e:
        load(bad, format="nw_ucla")
    assert e.value.line == 1 and e.value.path == str(bad)


def test_ucla_broken_json_names_its_line(ucla: Path, tmp_path: Path) -> None:
    d = json.loads((ucla / "a01_s01_e00_v02.json").read_text())
    text = json.dumps(d, indent=1)
    cut = text[: len(text) // 2]
    bad = tmp_path / "cut.json"
    bad.write_text(cut)
    with pytest.raises(InputFormatError, match="JSON") as e:
        load(bad)
    assert e.value.line == cut.count("\n") + 1


def test_body_option_only_for_multi_body(ucla: Path, tmp_path: Path) -> None:
    from kinemimic.cli import main

    with pytest.raises(SystemExit) as e:
        raise SystemExit(main(["retarget", str(ucla / "a01_s01_e00_v02.json"), "-o", str(tmp_path / "m.npz"),
                               "--body", "1"]))  # fmt: skip
    assert e.value.code == 2
