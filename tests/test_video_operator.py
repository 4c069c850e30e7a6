"""Real videos through the pose model and the operator rule: one person, two people, nobody.

``ntu_S001C001P001R001A001_rgb.avi``: one person drinking water, 3.4 s. ``sports2d_demo.mp4``: two people
outdoors; one stands on a box and does jumping jacks (hands above the head, again and again) and then a flip,
the other walks across in front of the box from about 2 s on and never raises a hand. To keep the tests
short, the one-person video is read whole and the two-person one up to 4 s, before the flip (every frame:
MediaPipe's tracking loses people when frames are skipped).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from kinemimic.pipeline import Pipeline
from kinemimic.robot import RobotModel
from kinemimic.runtime import hand_raised
from kinemimic.skeleton import Joint

pytest.importorskip("mediapipe")
cv2 = pytest.importorskip("cv2")

pytestmark = pytest.mark.slow
J = Joint
ARMS = ("l_shoulder_pitch", "l_shoulder_roll", "l_elbow", "r_shoulder_pitch", "r_shoulder_roll", "r_elbow")
LEGS = ("l_hip_roll", "l_hip_pitch", "l_knee", "r_hip_roll", "r_hip_pitch", "r_knee")


@pytest.fixture(scope="module")
def model(shared: Path) -> Path:
    p = shared / "models" / "mediapipe" / "pose_landmarker_full.task"
    if not p.is_file():
        pytest.skip("no shared pose model")
    return p


@pytest.fixture(scope="module")
def robot() -> RobotModel:
    return RobotModel.load("mbot")


def _video(shared: Path, name: str) -> Path:
    p = shared / "data" / "video" / name
    if not p.is_file():
        pytest.skip(f"no shared video {name}")
    return p


@pytest.fixture(scope="module")
def one_person(shared: Path, model: Path):
    from kinemimic.sources.video import read_video

    return read_video(_video(shared, "ntu_S001C001P001R001A001_rgb.avi"), model=str(model))


@pytest.fixture(scope="module")
def two_people(shared: Path, model: Path):
    from kinemimic.sources.video import read_video

    path = _video(shared, "sports2d_demo.mp4")
    return read_video(path, model=str(model), end_s=4.0, keep_bodies=True)


def _ranges_deg(robot: RobotModel, seq, names) -> dict[str, float]:
    res = Pipeline(robot).run(seq)
    q = res.motion.q[seq.tracked]
    idx = [robot.joint_names.index(n) for n in names]
    return {n: float(np.degrees(np.ptp(q[:, i]))) for n, i in zip(names, idx, strict=True)}


def test_one_person_becomes_the_operator_and_the_robot_moves(one_person, robot: RobotModel) -> None:
    seq = one_person
    op = seq.source["operator"]
    assert seq.source["people"] == 1
    assert [e["reason"] for e in op["events"] if e["kind"] == "acquired"] == ["alone"]
    first = float(seq.t[np.argmax(seq.tracked)])
    assert first <= 1.5  # after the settling time (1 s), not after a gesture nobody makes
    assert op["seconds"] > 0.5 * seq.t[-1]
    arms = _ranges_deg(robot, seq, ARMS)
    legs = _ranges_deg(robot, seq, LEGS)
    assert max(arms.values()) > 20.0, arms  # the drinking arm
    assert max(legs.values()) > 1.0, legs
    assert seq.source["pose_fps"] > 0 and seq.source["pose_ms"]["n"] == len(seq)


def test_two_people_the_first_alone_leads_and_is_kept_while_the_other_walks_by(two_people, robot) -> None:
    seq = two_people
    bodies = seq.source["bodies"]
    op = seq.source["operator"]
    assert seq.source["people"] == 2
    ids = {b.body_id for frame in bodies for b in frame}
    # who is who, from what they do: the jumper's hands go above the head, the walker's never do
    up = {i: np.mean([hand_raised(b) for f in bodies for b in f if b.body_id == i]) for i in ids}
    frames_of = {i: sum(1 for f in bodies for b in f if b.body_id == i) for i in ids}
    jumper = max((i for i in ids if frames_of[i] > 30), key=lambda i: up[i])
    walker = max((i for i in ids if i != jumper and frames_of[i] > 30), key=lambda i: frames_of[i])
    assert up[jumper] > 0.15 and up[walker] == 0.0
    # the jumper is alone in view first and takes control after the settling time; the walker, who comes into
    # view later and walks across in front of the box, never does
    acquired = [e for e in op["events"] if e["kind"] == "acquired"]
    assert [(e["body_id"], e["reason"]) for e in acquired] == [(jumper, "alone")]
    assert 0.9 <= acquired[0]["t"] <= 2.0
    t_both = min(float(seq.t[k]) for k, f in enumerate(bodies) if len(f) == 2)
    assert t_both > acquired[0]["t"]
    both = [k for k, f in enumerate(bodies) if {b.body_id for b in f} == {jumper, walker}]
    assert len(both) > 30 and all(seq.tracked[k] for k in both)  # kept the whole time both are in view
    # the robot follows the jumper: its arms swing with the jumping jacks, in time with the jumper's hands
    res = Pipeline(robot).run(seq)
    k = np.flatnonzero(seq.tracked)
    hand = np.array([max(seq.positions[i, J.HAND_LEFT, 1], seq.positions[i, J.HAND_RIGHT, 1]) for i in k])
    hand = hand - seq.positions[k, J.HEAD, 1]
    roll = res.motion.q[k][:, [robot.joint_names.index("l_shoulder_roll"), robot.joint_names.index("r_shoulder_roll")]]
    abduction = np.abs(roll).mean(axis=1)
    assert np.degrees(np.ptp(abduction)) > 40.0
    assert np.corrcoef(hand, abduction)[0, 1] > 0.5
    legs = _ranges_deg(robot, seq, LEGS)
    assert max(legs.values()) > 5.0, legs
