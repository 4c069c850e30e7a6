"""The built-in choreography: human skeleton sequences in Kinect layout, made from keyframed joint angles and
the body proportions of different people.

It is the embedded default of ``kinemimic demo`` and the ground truth of the round-trip tests, so its joint
angles mean exactly what the retargeting recovers:

- the body: a hip frame ``H`` (x forward, y left, z up) placed in the camera frame facing the sensor and
  tilted by ``body_yaw``, ``body_pitch`` (bow forward, +), ``body_roll`` (lean left, −) ; the chest frame
  ``S = H · R_x(trunk_roll)``;
- each arm: upper arm ``R_y(pitch) R_x(roll) (−z)`` in S, forearm ``R_y(pitch) R_x(roll) R_y(elbow) (−z)``
  (pitch −90° is an arm raised forward, left roll +90° a left arm out sideways, a forearm bent forward at a
  hanging arm is elbow < 0);
- each leg: thigh ``R_z(yaw) R_x(roll) R_y(pitch) (−z)``, shank ``R_z(yaw) R_x(roll) R_y(pitch) R_y(knee) (−z)``,
  each as long as the person's own;
- the head leans forward by ``head_lean``.

All angles in degrees in keyframes, radians in :func:`skeleton_from_angles`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from kinemimic.skeleton import TRACKED, Joint, SkeletonSequence, rot_x, rot_y, rot_z

FloatArray = NDArray[np.float64]

#: Angle names the generator understands (all default to 0).
ANGLES: tuple[str, ...] = (
    "body_yaw",
    "body_pitch",
    "body_roll",
    "trunk_roll",
    "head_lean",
    "l_shoulder_pitch",
    "l_shoulder_roll",
    "l_elbow",
    "r_shoulder_pitch",
    "r_shoulder_roll",
    "r_elbow",
    "l_hip_yaw",
    "l_hip_roll",
    "l_hip_pitch",
    "l_knee",
    "r_hip_yaw",
    "r_hip_roll",
    "r_hip_pitch",
    "r_knee",
)

#: Camera-frame axes of a person facing the sensor: forward = −z_cam, left = −x_cam, up = +y_cam.
R_CAM_FACING = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0]])


@dataclass(frozen=True)
class Body:
    """Segment lengths (m) of one person, as a Kinect skeleton would measure them."""

    height_m: float
    shoulder_width: float
    hip_width: float
    trunk: float
    head: float
    upper_arm: float
    forearm: float
    hand: float
    thigh: float
    shank: float
    foot: float
    ankle_height: float

    @classmethod
    def from_height(cls, height_m: float, rng: np.random.Generator | None = None, vary: float = 0.0) -> Body:
        """Anthropometric proportions of a person ``height_m`` tall; ``vary`` (e.g. 0.1) draws each segment ratio
        up to ±vary relative from ``rng``, for people of different builds."""
        ratios = dict(
            shoulder_width=0.20,
            hip_width=0.10,
            trunk=0.30,
            head=0.10,
            upper_arm=0.165,
            forearm=0.145,
            hand=0.05,
            thigh=0.235,
            shank=0.235,
            foot=0.06,
            ankle_height=0.04,
        )
        out = {}
        for k, r in ratios.items():
            f = 1.0 + (rng.uniform(-vary, vary) if (rng is not None and vary) else 0.0)
            out[k] = r * f * height_m
        return cls(height_m=height_m, **out)


def _angles(angles: Mapping[str, FloatArray | float], T: int) -> dict[str, FloatArray]:
    unknown = set(angles) - set(ANGLES)
    if unknown:
        raise ValueError(f"unknown angle name(s) {sorted(unknown)}; known: {', '.join(ANGLES)}")
    return {k: np.broadcast_to(np.asarray(angles.get(k, 0.0), dtype=np.float64), (T,)) for k in ANGLES}


def _apply(R: FloatArray, v: FloatArray) -> FloatArray:
    return np.einsum("...ij,...j->...i", R, v)


def skeleton_from_angles(
    angles: Mapping[str, FloatArray | float],
    body: Body,
    T: int | None = None,
    position_cam: Sequence[float] = (0.0, 0.0, 2.6),
    floor_y_cam: float | None = -0.9,
) -> FloatArray:
    """Joint positions (T, 20, 3) m in the camera frame for per-frame angles (rad, each (T,) or scalar).

    ``position_cam`` places the hip centre; with ``floor_y_cam`` the body is lifted or lowered per frame so its
    lower ankle stands ``body.ankle_height`` above that floor.
    """
    if T is None:
        T = max((np.size(v) for v in angles.values()), default=1)
    a = _angles(angles, T)
    ez = np.array([0.0, 0.0, 1.0])
    R_H = R_CAM_FACING @ (rot_z(a["body_yaw"]) @ rot_y(a["body_pitch"]) @ rot_x(a["body_roll"]))  # (T,3,3)
    R_S = R_H @ rot_x(a["trunk_roll"])
    p = np.zeros((T, 20, 3))
    J = Joint
    # torso, in the hip frame then to the camera
    sc_h = np.array([0.0, 0.0, body.trunk])
    p[:, J.SPINE] = _apply(R_H, np.array([0.0, 0.0, 0.33 * body.trunk]))
    p[:, J.SHOULDER_CENTER] = _apply(R_H, sc_h)
    lean = a["head_lean"]
    head_dir = np.stack([np.sin(lean), np.zeros(T), np.cos(lean)], -1)
    p[:, J.HEAD] = p[:, J.SHOULDER_CENTER] + _apply(R_S, body.head * head_dir)
    down = -ez
    for side, sgn, (sh, el, wr, ha) in (
        ("l", 1.0, (J.SHOULDER_LEFT, J.ELBOW_LEFT, J.WRIST_LEFT, J.HAND_LEFT)),
        ("r", -1.0, (J.SHOULDER_RIGHT, J.ELBOW_RIGHT, J.WRIST_RIGHT, J.HAND_RIGHT)),
    ):
        R_arm = rot_y(a[f"{side}_shoulder_pitch"]) @ rot_x(a[f"{side}_shoulder_roll"])
        u = _apply(R_S @ R_arm, down)
        f = _apply(R_S @ R_arm @ rot_y(a[f"{side}_elbow"]), down)
        p[:, sh] = p[:, J.SHOULDER_CENTER] + _apply(R_S, np.array([0.0, sgn * body.shoulder_width / 2, -0.02]))
        p[:, el] = p[:, sh] + body.upper_arm * u
        p[:, wr] = p[:, el] + body.forearm * f
        p[:, ha] = p[:, wr] + body.hand * f
    for side, sgn, (hj, kj, aj, fj) in (
        ("l", 1.0, (J.HIP_LEFT, J.KNEE_LEFT, J.ANKLE_LEFT, J.FOOT_LEFT)),
        ("r", -1.0, (J.HIP_RIGHT, J.KNEE_RIGHT, J.ANKLE_RIGHT, J.FOOT_RIGHT)),
    ):
        R_leg = rot_z(a[f"{side}_hip_yaw"]) @ rot_x(a[f"{side}_hip_roll"]) @ rot_y(a[f"{side}_hip_pitch"])
        thigh = _apply(R_leg, down)
        shank = _apply(R_leg @ rot_y(a[f"{side}_knee"]), down)
        hip_h = np.array([0.0, sgn * body.hip_width / 2, -0.06])
        p[:, hj] = _apply(R_H, hip_h)
        p[:, kj] = p[:, hj] + _apply(R_H, body.thigh * thigh)
        p[:, aj] = p[:, kj] + _apply(R_H, body.shank * shank)
        # the foot flat on the floor, pointing where the leg's yaw turns it
        yaw_total = a["body_yaw"] + a[f"{side}_hip_yaw"]
        fwd = _apply(R_CAM_FACING @ rot_z(yaw_total), np.array([1.0, 0.0, 0.0]))
        p[:, fj] = p[:, aj] + body.foot * fwd + np.array([0.0, -0.6 * body.ankle_height, 0.0])
    p += np.asarray(position_cam, dtype=np.float64)
    if floor_y_cam is not None:
        lowest = np.minimum(p[:, J.ANKLE_LEFT, 1], p[:, J.ANKLE_RIGHT, 1])
        p[:, :, 1] += (floor_y_cam + body.ankle_height - lowest)[:, None]
    return p


# --------------------------------------------------------------------------------------------- choreography


@dataclass(frozen=True)
class Move:
    """A named move: keyframes ``(time_s, {angle: degrees})``, held and blended with a cosine ease."""

    name: str
    keyframes: tuple[tuple[float, Mapping[str, float]], ...]

    @property
    def duration_s(self) -> float:
        return self.keyframes[-1][0]


def _wave_keys(side: str, t0: float, n: int, period: float) -> list[tuple[float, dict[str, float]]]:
    sgn = 1.0 if side == "l" else -1.0
    keys = []
    for i in range(n):
        for j, el in enumerate((-60.0, -110.0)):
            keys.append(
                (
                    t0 + (i + j / 2) * period,
                    {
                        f"{side}_shoulder_pitch": -90.0,
                        f"{side}_shoulder_roll": sgn * 95.0,
                        f"{side}_elbow": el,
                    },
                )
            )
    return keys


NEUTRAL: dict[str, float] = {
    "l_shoulder_roll": 8.0,
    "r_shoulder_roll": -8.0,
    "l_elbow": -10.0,
    "r_elbow": -10.0,
}

MOVES: tuple[Move, ...] = (
    Move(
        "raise hand",
        (
            (0.0, NEUTRAL),
            (
                1.2,
                {
                    "l_shoulder_roll": 165.0,
                    "l_shoulder_pitch": -10.0,
                    "r_shoulder_roll": -8.0,
                    "l_elbow": -15.0,
                },
            ),
            (
                2.2,
                {
                    "l_shoulder_roll": 165.0,
                    "l_shoulder_pitch": -10.0,
                    "r_shoulder_roll": -8.0,
                    "l_elbow": -15.0,
                },
            ),
            (3.4, NEUTRAL),
        ),
    ),
    Move(
        "wave",
        (
            (0.0, NEUTRAL),
            *_wave_keys("r", 1.0, 3, 0.6),
            (3.4, {**NEUTRAL, "r_shoulder_pitch": -90.0, "r_shoulder_roll": -95.0, "r_elbow": -90.0}),
            (4.4, NEUTRAL),
        ),
    ),
    Move(
        "arms out",
        (
            (0.0, NEUTRAL),
            (1.0, {"l_shoulder_roll": 90.0, "r_shoulder_roll": -90.0}),
            (2.0, {"l_shoulder_roll": 90.0, "r_shoulder_roll": -90.0, "trunk_roll": 8.0}),
            (3.0, {"l_shoulder_roll": 90.0, "r_shoulder_roll": -90.0, "trunk_roll": -8.0}),
            (4.0, NEUTRAL),
        ),
    ),
    Move(
        "squat",
        (
            (0.0, NEUTRAL),
            (
                1.5,
                {
                    "l_hip_pitch": -60.0,
                    "r_hip_pitch": -60.0,
                    "l_knee": 100.0,
                    "r_knee": 100.0,
                    "body_pitch": 25.0,
                    "l_shoulder_pitch": -80.0,
                    "r_shoulder_pitch": -80.0,
                },
            ),
            (
                2.3,
                {
                    "l_hip_pitch": -60.0,
                    "r_hip_pitch": -60.0,
                    "l_knee": 100.0,
                    "r_knee": 100.0,
                    "body_pitch": 25.0,
                    "l_shoulder_pitch": -80.0,
                    "r_shoulder_pitch": -80.0,
                },
            ),
            (3.8, NEUTRAL),
        ),
    ),
    Move(
        "bow",
        (
            (0.0, NEUTRAL),
            (
                1.4,
                {**NEUTRAL, "body_pitch": 40.0, "l_hip_pitch": 38.0, "r_hip_pitch": 38.0, "head_lean": 20.0},
            ),
            (
                2.2,
                {**NEUTRAL, "body_pitch": 40.0, "l_hip_pitch": 38.0, "r_hip_pitch": 38.0, "head_lean": 20.0},
            ),
            (3.6, NEUTRAL),
        ),
    ),
    Move(
        "lean",
        (
            (0.0, NEUTRAL),
            (
                1.2,
                {
                    **NEUTRAL,
                    "body_roll": -12.0,
                    "l_hip_roll": 12.0,
                    "r_hip_roll": 12.0,
                    "trunk_roll": -6.0,
                    "l_shoulder_roll": 40.0,
                },
            ),
            (
                2.4,
                {
                    **NEUTRAL,
                    "body_roll": 12.0,
                    "l_hip_roll": -12.0,
                    "r_hip_roll": -12.0,
                    "trunk_roll": 6.0,
                    "r_shoulder_roll": -40.0,
                },
            ),
            (3.6, NEUTRAL),
        ),
    ),
    Move(
        "stand on one leg",
        (
            (0.0, NEUTRAL),
            (
                1.5,
                {
                    **NEUTRAL,
                    "l_hip_pitch": -50.0,
                    "l_knee": 80.0,
                    "l_shoulder_roll": 60.0,
                    "r_shoulder_roll": -60.0,
                    "body_roll": 3.0,
                    "r_hip_roll": -3.0,
                },
            ),
            (
                3.0,
                {
                    **NEUTRAL,
                    "l_hip_pitch": -50.0,
                    "l_knee": 80.0,
                    "l_shoulder_roll": 60.0,
                    "r_shoulder_roll": -60.0,
                    "body_roll": 3.0,
                    "r_hip_roll": -3.0,
                },
            ),
            (4.5, NEUTRAL),
        ),
    ),
    Move(
        "kick",
        (
            (0.0, NEUTRAL),
            (1.2, {**NEUTRAL, "r_hip_pitch": -30.0, "r_knee": 90.0, "l_shoulder_roll": 30.0}),
            (1.7, {**NEUTRAL, "r_hip_pitch": -65.0, "r_knee": 15.0, "l_shoulder_roll": 30.0}),
            (2.4, {**NEUTRAL, "r_hip_pitch": -30.0, "r_knee": 90.0, "l_shoulder_roll": 30.0}),
            (3.6, NEUTRAL),
        ),
    ),
)

#: The demo's people: heights across 1.5–1.95 m with different builds.
PEOPLE: tuple[tuple[str, float, float, int], ...] = (
    ("A", 1.52, 0.10, 1),
    ("B", 1.68, 0.10, 2),
    ("C", 1.80, 0.12, 3),
    ("D", 1.95, 0.10, 4),
)


def move_angles(move: Move, fps: float = 30.0) -> dict[str, FloatArray]:
    """Per-frame angles (rad) of one move, eased between keyframes."""
    times = np.array([k[0] for k in move.keyframes])
    t = np.arange(0.0, move.duration_s + 1e-9, 1.0 / fps)
    out = {}
    names = {n for _, kf in move.keyframes for n in kf}
    for name in names:
        vals = np.array([kf.get(name, 0.0) for _, kf in move.keyframes])
        i = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)
        w = np.clip((t - times[i]) / np.maximum(times[i + 1] - times[i], 1e-9), 0.0, 1.0)
        w = 0.5 - 0.5 * np.cos(np.pi * w)
        out[name] = np.deg2rad((1 - w) * vals[i] + w * vals[i + 1])
    return out


def choreography(
    moves: Sequence[Move] = MOVES, body: Body | None = None, fps: float = 30.0, name: str = "builtin"
) -> SkeletonSequence:
    """The moves one after another, performed by ``body`` (default: a 1.75 m person)."""
    body = body or Body.from_height(1.75)
    chunks: dict[str, list[FloatArray]] = {k: [] for k in ANGLES}
    marks = []
    t0 = 0.0
    for mv in moves:
        a = move_angles(mv, fps)
        T = len(next(iter(a.values())))
        marks.append((t0, mv.name))
        for k in ANGLES:
            chunks[k].append(a.get(k, np.zeros(T)))
        t0 += T / fps
    angles = {k: np.concatenate(v) for k, v in chunks.items()}
    T = len(angles["l_knee"])
    p = skeleton_from_angles(angles, body, T)
    state = np.full((T, 20), TRACKED, np.int8)
    return SkeletonSequence(
        np.arange(T) / fps,
        p,
        state,
        {
            "format": "choreography",
            "path": name,
            "fps": fps,
            "marks": marks,
            "height_m": body.height_m,
            "angles_rad": angles,
        },
    )


def demo_people(seed: int = 0) -> list[tuple[str, Body]]:
    """The demo's performers, each with proportions drawn from ``seed``."""
    out = []
    for label, h, vary, s in PEOPLE:
        out.append((label, Body.from_height(h, np.random.default_rng(seed * 100 + s), vary)))
    return out


def with_height(body: Body, height_m: float) -> Body:
    scale = height_m / body.height_m
    return replace(
        body,
        **{
            k: getattr(body, k) * scale
            for k in (
                "shoulder_width",
                "hip_width",
                "trunk",
                "head",
                "upper_arm",
                "forearm",
                "hand",
                "thigh",
                "shank",
                "foot",
                "ankle_height",
            )
        },
        height_m=height_m,
    )
