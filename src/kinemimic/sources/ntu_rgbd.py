"""NTU RGB+D (Shahroudy et al., CVPR 2016; RGB+D 120, Liu et al., TPAMI 2019): Kinect v2 skeletons, 30 Hz.

``.skeleton`` text (CRLF): the number of frames; per frame the number of bodies; per body a line of 10 values
(body id, a 17-digit integer read as int64; clipped edges; left and right hand confidence and state;
restricted flag; lean x y; tracking state), the number of joints (25) and 25 lines of 12 values: x y z (m,
Kinect v2 camera space), depth-image x y, colour-image x y, orientation W X Y Z, tracking state (0 not
tracked, 1 inferred, 2 tracked). The 25 Kinect v2 joints map onto the 20 of Kinect v1 by
:data:`~kinemimic.sources.joint_map.KINECT_V2` (SpineBase -> HipCenter, SpineMid -> Spine, SpineShoulder ->
ShoulderCenter; Neck, hand tips and thumbs unused). The tracking state is the joint's state as it is (the
other readers derive it from a confidence); a joint at exactly (0, 0, 0) is not tracked. ``t`` = frame / 30 s.

Axes and sides, checked on the two shared sequences (A011 reading, one person; A058 shaking hands, two):

- y is up: median heights Head 0.79 > SpineShoulder 0.63 > SpineBase 0.20 > feet -0.47 m (A011), the same
  order for both people of A058; z grows away from the sensor (3.1-3.8 m at the people);
- the people face the sensor and the labels sit on the sides the Kinect v1 frame puts them (x toward the
  sensor's left): ShoulderLeft has the smaller x in every frame of all three bodies, and the person's forward,
  (ShoulderLeft - ShoulderRight) x (SpineBase -> Head), points toward the sensor (z < 0) in every frame;
- the side from the action: in A058 the two right hands meet (closest 17 mm apart; the left hands stay 1.07 m
  apart, a right and a left 0.52 m at closest), and each person's HandRight moves most and rises (0.45 and 0.62 m
  sideways range against 0.22 and 0.31 m for HandLeft). So no axis is flipped: the conversion is the identity
  on positions and the table above on joints.

Several bodies per frame: ``body`` chooses one. None: the operator rule of
:mod:`kinemimic.sources.operator` over the frames (whoever raises a hand above the head for 0.5 s); when nobody
does, the first tracked body (the smallest id in view first). An int that is one of the file's body ids is that
body; else an index 0..n-1 into the bodies in order of first appearance. The chosen body's frames form the
sequence; frames it is absent from are not tracked (all zeros).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from kinemimic.errors import ConfigError, InputFormatError
from kinemimic.skeleton import N_JOINTS, NOT_TRACKED, Skeleton, SkeletonSequence
from kinemimic.sources import parse_table, read_lines
from kinemimic.sources.joint_map import KINECT_V2, remap

__all__ = ["FPS", "N_JOINTS_V2", "load", "read_bodies"]

#: Frame rate (Hz) of Kinect v2.
FPS = 30.0

#: Joints per body in the file (Kinect v2).
N_JOINTS_V2 = 25

_INFO_COLUMNS = 10
_JOINT_COLUMNS = 12
_INT64_MAX = int(np.iinfo(np.int64).max)


def _int(path: Path, lines: list[str], i: int, what: str, lo: int, hi: int) -> int:
    if i >= len(lines):
        raise InputFormatError(path, len(lines), f"file ends where {what} was expected (truncated?)")
    tok = lines[i].strip()
    try:
        v = int(tok)
    except ValueError:
        raise InputFormatError(path, i + 1, f"{what}: {tok[:40]!r} is not an integer") from None
    if not lo <= v <= hi:
        raise InputFormatError(path, i + 1, f"{what} {v} outside [{lo}, {hi}]")
    return v


def read_bodies(path: str | Path) -> tuple[int, dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]]]:
    """``(n_frames, {body_id: (frames, positions, state)})`` in order of first appearance.

    ``frames`` (K,) the frame indices the body is in, ``positions`` (K, 25, 3) m and ``state`` (K, 25) int8,
    Kinect v2 joint order, as in the file. Raises InputFormatError naming the line at fault.
    """
    path = Path(path)
    lines = read_lines(path)
    n_frames = _int(path, lines, 0, "frame count", 0, 10_000_000)
    i = 1
    acc: dict[int, tuple[list[int], list[np.ndarray]]] = {}
    for f in range(n_frames):
        nb = _int(path, lines, i, f"body count of frame {f + 1}", 0, 64)
        i += 1
        seen: set[int] = set()
        for _ in range(nb):
            if i >= len(lines):
                raise InputFormatError(path, len(lines), f"file ends inside frame {f + 1} (truncated?)")
            info = lines[i].split()
            if len(info) != _INFO_COLUMNS:
                raise InputFormatError(path, i + 1, f"body line: expected {_INFO_COLUMNS} values, found {len(info)}")
            try:
                bid = int(info[0])
            except ValueError:
                raise InputFormatError(path, i + 1, f"body id {info[0][:40]!r} is not an integer") from None
            if not 0 <= bid <= _INT64_MAX:
                raise InputFormatError(path, i + 1, f"body id {bid} outside the int64 range")
            if bid in seen:
                raise InputFormatError(path, i + 1, f"body {bid} twice in frame {f + 1}")
            seen.add(bid)
            parse_table(path, lines[i : i + 1], _INFO_COLUMNS, first_line=i + 1)
            nj = _int(path, lines, i + 1, "joint count", 0, 1000)
            if nj != N_JOINTS_V2:
                raise InputFormatError(path, i + 2, f"{nj} joints: Kinect v2 bodies have {N_JOINTS_V2}")
            first = i + 2
            block = lines[first : first + nj]
            if len(block) < nj:
                raise InputFormatError(path, len(lines), f"file ends inside body {bid} of frame {f + 1} (truncated?)")
            table = parse_table(path, block, _JOINT_COLUMNS, first_line=first + 1)
            st = table[:, 11]
            bad = ~np.isin(st, (0.0, 1.0, 2.0))
            if bad.any():
                k = int(np.argmax(bad))
                raise InputFormatError(path, first + k + 1, f"tracking state {block[k].split()[11]!r} not 0, 1 or 2")
            frames, joints = acc.setdefault(bid, ([], []))
            frames.append(f)
            joints.append(table)
            i = first + nj
    rest = [k for k in range(i, len(lines)) if lines[k].strip()]
    if rest:
        raise InputFormatError(path, rest[0] + 1, f"unexpected data after the {n_frames} frames the file announces")
    out = {}
    for bid, (frames, joints) in acc.items():
        j = np.array(joints)
        out[bid] = (np.array(frames, dtype=np.int64), j[:, :, :3].copy(), j[:, :, 11].astype(np.int8))
    return n_frames, out


def _choose(path: Path, n_frames: int, bodies: dict, body: int | str | None) -> tuple[int, str]:
    ids = list(bodies)
    if body is not None:
        try:
            b = int(body)
        except ValueError:
            raise ConfigError(f"--body {body!r}: not a body id or index") from None
        if b in bodies:
            return b, "id"
        if 0 <= b < len(ids):
            return ids[b], "index"
        raise ConfigError(f"--body {body}: {path} has {len(ids)} bodies (ids {', '.join(map(str, ids)) or 'none'})")
    if not ids:
        raise InputFormatError(path, None, "no body in any frame")
    if len(ids) == 1:
        return ids[0], "only"
    from kinemimic.sources.operator import OperatorSelector, OperatorSettings

    per_frame: list[list[Skeleton]] = [[] for _ in range(n_frames)]
    for bid, (frames, pos, st) in bodies.items():
        p20, s20 = remap(pos, KINECT_V2), remap(st, KINECT_V2)
        for k, f in enumerate(frames):
            per_frame[f].append(Skeleton(f / FPS, p20[k], s20[k], bid))
    for policy in ("raise_hand", "first"):
        sel = OperatorSelector(OperatorSettings(policy=policy))
        for f, sk in enumerate(per_frame):
            op = sel.update(sk, f / FPS)
            if op is not None:
                return op.body_id, "operator" if policy == "raise_hand" else "first"
    return ids[0], "first"


def load(path: str | Path, body: int | str | None = None) -> SkeletonSequence:
    """Read an NTU RGB+D ``.skeleton`` file: one body (see ``body`` in the module docstring) as a sequence.

    ``t`` (T,) s at 30 Hz, T the file's frame count; ``positions`` (T, 20, 3) m, camera frame, Kinect v1 joint
    order; ``state`` (T, 20) the file's tracking states. ``source``: ``path``, ``format`` ("ntu_rgbd"), ``fps``,
    ``bodies`` (the file's body ids), ``body_id`` and ``selected_by`` ("only", "operator", "first", "id",
    "index"). ``body_id`` of the sequence is the chosen id.
    """
    path = Path(path)
    n_frames, bodies = read_bodies(path)
    if n_frames == 0:
        raise InputFormatError(path, 1, "no frames")
    bid, how = _choose(path, n_frames, bodies, body)
    frames, pos, st = bodies[bid]
    positions = np.zeros((n_frames, N_JOINTS, 3))
    state = np.full((n_frames, N_JOINTS), NOT_TRACKED, dtype=np.int8)
    positions[frames] = remap(pos, KINECT_V2)
    state[frames] = remap(st, KINECT_V2)
    state[np.all(positions == 0.0, axis=2)] = NOT_TRACKED
    source = {
        "path": str(path),
        "format": "ntu_rgbd",
        "fps": FPS,
        "bodies": [int(b) for b in bodies],
        "body_id": int(bid),
        "selected_by": how,
    }
    return SkeletonSequence(np.arange(n_frames) / FPS, positions, state, source, int(bid))
