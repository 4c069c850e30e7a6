"""Skeleton value types: the 20 Kinect v1 joints, one frame, a sequence, and the paper's body frames.

Frames used here:

- **camera frame**: as the sensor reports it (Kinect SDK v1 skeleton space: x toward the sensor's left, y up,
  z away from the sensor into the scene; right-handed, metres). Every reader converts its data to this frame.
- **hip frame** ``H``: origin at HipCenter; z up the spine (HipCenter -> ShoulderCenter), y toward the person's
  left (HipRight -> HipLeft, made orthogonal to z), x = y x z, the person's forward.
- **shoulder frame** ``S``: the paper's body frame, origin where the spine and shoulder axes meet
  (ShoulderCenter); ``S = H @ R_x(trunk_roll)``: the hip frame rolled about its forward axis so that its y axis
  lies along ShoulderRight -> ShoulderLeft. The robot has one trunk DOF (roll), so the twist between shoulders
  and hips is not represented.

Rotation matrices are written ``R_a_b``: the columns are the axes of frame b expressed in frame a, so
``v_a = R_a_b @ v_b``.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


class Joint(IntEnum):
    """The 20 Kinect SDK v1 joints, in the SDK's order (the order of every array in this package)."""

    HIP_CENTER = 0
    SPINE = 1
    SHOULDER_CENTER = 2
    HEAD = 3
    SHOULDER_LEFT = 4
    ELBOW_LEFT = 5
    WRIST_LEFT = 6
    HAND_LEFT = 7
    SHOULDER_RIGHT = 8
    ELBOW_RIGHT = 9
    WRIST_RIGHT = 10
    HAND_RIGHT = 11
    HIP_LEFT = 12
    KNEE_LEFT = 13
    ANKLE_LEFT = 14
    FOOT_LEFT = 15
    HIP_RIGHT = 16
    KNEE_RIGHT = 17
    ANKLE_RIGHT = 18
    FOOT_RIGHT = 19


N_JOINTS = 20

#: Tracking states, as the Kinect SDK reports them.
NOT_TRACKED = 0
INFERRED = 1
TRACKED = 2

#: Bones of the Kinect skeleton as (parent, child) pairs, for drawing and for bone-length checks.
BONES: tuple[tuple[Joint, Joint], ...] = (
    (Joint.HIP_CENTER, Joint.SPINE),
    (Joint.SPINE, Joint.SHOULDER_CENTER),
    (Joint.SHOULDER_CENTER, Joint.HEAD),
    (Joint.SHOULDER_CENTER, Joint.SHOULDER_LEFT),
    (Joint.SHOULDER_LEFT, Joint.ELBOW_LEFT),
    (Joint.ELBOW_LEFT, Joint.WRIST_LEFT),
    (Joint.WRIST_LEFT, Joint.HAND_LEFT),
    (Joint.SHOULDER_CENTER, Joint.SHOULDER_RIGHT),
    (Joint.SHOULDER_RIGHT, Joint.ELBOW_RIGHT),
    (Joint.ELBOW_RIGHT, Joint.WRIST_RIGHT),
    (Joint.WRIST_RIGHT, Joint.HAND_RIGHT),
    (Joint.HIP_CENTER, Joint.HIP_LEFT),
    (Joint.HIP_LEFT, Joint.KNEE_LEFT),
    (Joint.KNEE_LEFT, Joint.ANKLE_LEFT),
    (Joint.ANKLE_LEFT, Joint.FOOT_LEFT),
    (Joint.HIP_CENTER, Joint.HIP_RIGHT),
    (Joint.HIP_RIGHT, Joint.KNEE_RIGHT),
    (Joint.KNEE_RIGHT, Joint.ANKLE_RIGHT),
    (Joint.ANKLE_RIGHT, Joint.FOOT_RIGHT),
)

#: Joint index of each joint's left/right counterpart (itself for joints on the midline).
MIRROR_INDEX: tuple[int, ...] = tuple(
    Joint[j.name.replace("LEFT", "RIGHT")]
    if "LEFT" in j.name
    else Joint[j.name.replace("RIGHT", "LEFT")]
    if "RIGHT" in j.name
    else j
    for j in Joint
)


def _readonly(a: NDArray[Any]) -> NDArray[Any]:
    a = np.array(a, copy=True)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class Skeleton:
    """One tracked body at one instant, in the camera frame.

    ``positions`` (20, 3) m in Kinect SDK joint order; ``state`` (20,) int8, 0 not tracked / 1 inferred /
    2 tracked; ``t`` in s; ``body_id`` tells bodies apart when several are in view.
    """

    t: float
    positions: FloatArray
    state: NDArray[np.int8]
    body_id: int = 0

    def __post_init__(self) -> None:
        p = np.asarray(self.positions, dtype=np.float64)
        s = np.asarray(self.state, dtype=np.int8)
        if p.shape != (N_JOINTS, 3):
            raise ValueError(f"Skeleton.positions must have shape (20, 3), got {p.shape}")
        if s.shape != (N_JOINTS,):
            raise ValueError(f"Skeleton.state must have shape (20,), got {s.shape}")
        object.__setattr__(self, "positions", _readonly(p))
        object.__setattr__(self, "state", _readonly(s))
        object.__setattr__(self, "t", float(self.t))

    @property
    def tracked(self) -> bool:
        """True when the torso joints the retargeting needs are tracked or inferred."""
        core = (Joint.HIP_CENTER, Joint.SHOULDER_CENTER, Joint.SHOULDER_LEFT, Joint.SHOULDER_RIGHT)
        return bool(np.all(self.state[list(core)] > NOT_TRACKED))

    def __getitem__(self, joint: Joint) -> FloatArray:
        return self.positions[int(joint)]


@dataclass(frozen=True)
class SkeletonSequence:
    """A recording of one body: ``t`` (T,) s, ``positions`` (T, 20, 3) m camera frame, ``state`` (T, 20) int8.

    ``source`` holds metadata (``path``, ``format``, ``fps``, and per-format extras such as gesture marks or
    action segments). Iterating yields :class:`Skeleton` frames.
    """

    t: FloatArray
    positions: FloatArray
    state: NDArray[np.int8]
    source: Mapping[str, Any] = field(default_factory=dict)
    body_id: int = 0

    def __post_init__(self) -> None:
        t = np.asarray(self.t, dtype=np.float64)
        p = np.asarray(self.positions, dtype=np.float64)
        s = np.asarray(self.state, dtype=np.int8)
        if t.ndim != 1:
            raise ValueError(f"SkeletonSequence.t must have shape (T,), got {t.shape}")
        if p.shape != (t.shape[0], N_JOINTS, 3):
            raise ValueError(f"SkeletonSequence.positions must have shape ({t.shape[0]}, 20, 3), got {p.shape}")
        if s.shape != (t.shape[0], N_JOINTS):
            raise ValueError(f"SkeletonSequence.state must have shape ({t.shape[0]}, 20), got {s.shape}")
        if t.shape[0] > 1 and np.any(np.diff(t) <= 0):
            raise ValueError("SkeletonSequence.t must increase strictly")
        object.__setattr__(self, "t", _readonly(t))
        object.__setattr__(self, "positions", _readonly(p))
        object.__setattr__(self, "state", _readonly(s))
        object.__setattr__(self, "source", dict(self.source))

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def __iter__(self) -> Iterator[Skeleton]:
        for i in range(len(self)):
            yield self.frame(i)

    def frame(self, i: int) -> Skeleton:
        return Skeleton(self.t[i], self.positions[i], self.state[i], self.body_id)

    @property
    def fps(self) -> float:
        """Nominal frame rate: the source's own when it states one, else from the median frame interval."""
        if "fps" in self.source:
            return float(self.source["fps"])
        if len(self) < 2:
            return 30.0
        return float(1.0 / np.median(np.diff(self.t)))

    @property
    def tracked(self) -> NDArray[np.bool_]:
        """(T,) True where the torso joints are tracked or inferred."""
        core = [Joint.HIP_CENTER, Joint.SHOULDER_CENTER, Joint.SHOULDER_LEFT, Joint.SHOULDER_RIGHT]
        return np.all(self.state[:, core] > NOT_TRACKED, axis=1)

    def slice(self, start: int, stop: int | None = None) -> SkeletonSequence:
        sl = slice(start, stop)
        return SkeletonSequence(self.t[sl], self.positions[sl], self.state[sl], self.source, self.body_id)

    def only_tracked(self) -> SkeletonSequence:
        """The frames in which the body is tracked (drops the leading and trailing empty rows)."""
        m = self.tracked
        return SkeletonSequence(self.t[m], self.positions[m], self.state[m], self.source, self.body_id)

    def resampled(self, rate_hz: float) -> SkeletonSequence:
        """The tracked frames at ``rate_hz``, from the first to the last: each new frame's positions linearly
        interpolated between the two recorded frames around it (as the live loop does between its two newest),
        its tracking states the earlier one's; ``source["fps"]`` is the new rate."""
        if not rate_hz > 0:
            raise ValueError(f"SkeletonSequence.resampled: rate_hz must be > 0, got {rate_hz}")
        seq = self.only_tracked()
        if len(seq) < 2:
            raise ValueError("SkeletonSequence.resampled needs at least two tracked frames")
        t = seq.t[0] + np.arange(int(np.floor((seq.t[-1] - seq.t[0]) * rate_hz + 1e-9)) + 1) / rate_hz
        j = np.clip(np.searchsorted(seq.t, t, side="right") - 1, 0, len(seq) - 2)
        w = np.clip((t - seq.t[j]) / (seq.t[j + 1] - seq.t[j]), 0.0, 1.0)[:, None, None]
        pos = (1.0 - w) * seq.positions[j] + w * seq.positions[j + 1]
        return SkeletonSequence(t, pos, seq.state[j], {**self.source, "fps": float(rate_hz)}, self.body_id)

    @staticmethod
    def from_frames(frames: list[Skeleton], source: Mapping[str, Any] | None = None) -> SkeletonSequence:
        if not frames:
            raise ValueError("SkeletonSequence.from_frames needs at least one frame")
        return SkeletonSequence(
            np.array([f.t for f in frames]),
            np.stack([f.positions for f in frames]),
            np.stack([f.state for f in frames]),
            source or {},
            frames[0].body_id,
        )


# --------------------------------------------------------------------------------------------------------------
# Body frames (vectorised over any leading shape).


def _normalize(v: FloatArray) -> FloatArray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, 1e-12)


def hip_frame(p_cam: FloatArray) -> FloatArray:
    """Rotation ``R_cam_hip`` (..., 3, 3) of the hip frame from joint positions (..., 20, 3) in the camera frame."""
    z = _normalize(p_cam[..., Joint.SHOULDER_CENTER, :] - p_cam[..., Joint.HIP_CENTER, :])
    y = p_cam[..., Joint.HIP_LEFT, :] - p_cam[..., Joint.HIP_RIGHT, :]
    y = _normalize(y - np.sum(y * z, axis=-1, keepdims=True) * z)
    x = np.cross(y, z)
    return np.stack([x, y, z], axis=-1)


def trunk_roll(p_cam: FloatArray, R_cam_hip: FloatArray) -> FloatArray:
    """Roll (...,) rad of the shoulder line about the hip frame's forward axis (positive: left shoulder up)."""
    s = p_cam[..., Joint.SHOULDER_LEFT, :] - p_cam[..., Joint.SHOULDER_RIGHT, :]
    sy = np.sum(s * R_cam_hip[..., :, 1], axis=-1)
    sz = np.sum(s * R_cam_hip[..., :, 2], axis=-1)
    return np.arctan2(sz, sy)


def rot_x(a: FloatArray | float) -> FloatArray:
    """Rotation matrices (..., 3, 3) about x by angle(s) ``a`` rad."""
    a = np.asarray(a, dtype=np.float64)
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([o, z, z], -1), np.stack([z, c, -s], -1), np.stack([z, s, c], -1)], -2)


def rot_y(a: FloatArray | float) -> FloatArray:
    """Rotation matrices (..., 3, 3) about y by angle(s) ``a`` rad."""
    a = np.asarray(a, dtype=np.float64)
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([c, z, s], -1), np.stack([z, o, z], -1), np.stack([-s, z, c], -1)], -2)


def rot_z(a: FloatArray | float) -> FloatArray:
    """Rotation matrices (..., 3, 3) about z by angle(s) ``a`` rad."""
    a = np.asarray(a, dtype=np.float64)
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2)


def shoulder_frame(p_cam: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``(R_cam_hip, R_cam_shoulder, roll)``: both body frames and the trunk roll between them."""
    R_h = hip_frame(p_cam)
    roll = trunk_roll(p_cam, R_h)
    return R_h, R_h @ rot_x(roll), roll
