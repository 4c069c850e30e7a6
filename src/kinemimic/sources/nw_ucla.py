"""Northwestern-UCLA Multiview Action3D (Wang et al., CVPR 2014), the preprocessed ``all_sqe`` JSON release.

One JSON object per sequence: ``file_name`` (``aAA_sSS_eEE_vVV``), ``label`` (an integer, 1-10 in the files:
a01 -> 1 ... a06 -> 6, a08 -> 7, a09 -> 8, a11 -> 9, a12 -> 10) and ``skeletons``: frames x 20 joints x (x y z),
metres, Kinect v1 SDK joint order (:data:`~kinemimic.sources.joint_map.KINECT_V1`). No timestamps and no
confidences: ``t`` = frame / 30 s (the sensor's rate), every joint tracked but one at exactly (0, 0, 0).

Axes and sides, checked on the 93 shared sequences (4 504 frames, none all zero, all finite):

- y is up: median heights Head 0.77 > ShoulderCenter 0.61 > shoulders 0.52 > HipCenter 0.20 > knees -0.31 >
  ankles -0.65 > feet -0.71 m; z grows away from the sensor (about 2.5-2.8 m at the person);
- the people face the sensor with the labels where the Kinect v1 frame puts them: ShoulderLeft has the smaller
  x in 99.2% of frames, and the person's forward, (ShoulderLeft - ShoulderRight) x (HipCenter -> Head), points
  toward the sensor (z < 0) in 98.9% of frames; in 64-73% of frames the feet are nearer the sensor than the
  ankles;
- the side from the action: in a01 (pick up with one hand) HandRight reaches lower than HandLeft (relative to
  HipCenter) in 8 of the 9 sequences, the picking hand of right-handed people. The conversion is the identity.

The label numbering differs from the 0-9 sometimes described: the files hold 1-10, checked against the action
in every file name.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from kinemimic.errors import InputFormatError
from kinemimic.skeleton import N_JOINTS, NOT_TRACKED, TRACKED, SkeletonSequence
from kinemimic.sources.joint_map import KINECT_V1, remap

__all__ = ["ACTIONS", "FPS", "load"]

#: Frame rate (Hz) assumed (the Kinect v1 sensor's).
FPS = 30.0

#: Action of each label: (dataset action id, name).
ACTIONS: dict[int, tuple[str, str]] = {
    1: ("a01", "pick up with one hand"),
    2: ("a02", "pick up with two hands"),
    3: ("a03", "drop trash"),
    4: ("a04", "walk around"),
    5: ("a05", "sit down"),
    6: ("a06", "stand up"),
    7: ("a08", "donning"),
    8: ("a09", "doffing"),
    9: ("a11", "throw"),
    10: ("a12", "carry"),
}


def _line_of(text: str, pos: int) -> int:
    return text.count("\n", 0, max(pos, 0)) + 1


def load(path: str | Path) -> SkeletonSequence:
    """Read an N-UCLA ``all_sqe`` JSON sequence.

    ``t`` (T,) s at 30 Hz; ``positions`` (T, 20, 3) m, camera frame, Kinect SDK order; ``state`` (T, 20).
    ``source``: ``path``, ``format`` ("nw_ucla"), ``fps``, ``name`` (the file_name field), ``label`` and
    ``action`` (e.g. "a11 throw") when the label is known. Broken JSON raises InputFormatError with its line;
    a wrong structure names the frame and joint, at the line where ``skeletons`` starts.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise InputFormatError(path, None, "no such file") from None
    except OSError as e:
        raise InputFormatError(path, None, f"cannot read: {e.strerror or e}") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise InputFormatError(path, data.count(b"\n", 0, e.start) + 1, "not UTF-8 text") from None
    if not text.strip():
        raise InputFormatError(path, None, "empty file")
    try:
        obj: Any = json.loads(text)
    except json.JSONDecodeError as e:
        raise InputFormatError(path, e.lineno, f"not valid JSON: {e.msg} (column {e.colno})") from None
    if not isinstance(obj, dict):
        raise InputFormatError(path, 1, "expected a JSON object with 'skeletons'")
    key_line = _line_of(text, text.find('"skeletons"'))
    if "skeletons" not in obj:
        raise InputFormatError(path, 1, "no 'skeletons' field")
    frames = obj["skeletons"]
    if not isinstance(frames, list) or not frames:
        raise InputFormatError(path, key_line, "'skeletons' must be a non-empty list of frames")
    for f, fr in enumerate(frames):
        if not isinstance(fr, list) or len(fr) != N_JOINTS:
            n = len(fr) if isinstance(fr, list) else type(fr).__name__
            raise InputFormatError(path, key_line, f"skeletons[{f}]: expected {N_JOINTS} joints, found {n}")
        for j, p in enumerate(fr):
            if (
                not isinstance(p, list)
                or len(p) != 3
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in p)
            ):
                raise InputFormatError(path, key_line, f"skeletons[{f}][{j}]: expected 3 finite numbers, got {p!r:.60}")
    raw = np.array(frames, dtype=np.float64)
    positions = remap(raw, KINECT_V1)
    state = np.where(np.all(positions == 0.0, axis=2), NOT_TRACKED, TRACKED).astype(np.int8)
    source: dict[str, Any] = {"path": str(path), "format": "nw_ucla", "fps": FPS}
    name = obj.get("file_name")
    if name is not None:
        if not isinstance(name, str):
            raise InputFormatError(path, 1, f"'file_name' must be a string, got {name!r:.40}")
        source["name"] = name
    label = obj.get("label")
    if label is not None:
        if not isinstance(label, int) or isinstance(label, bool):
            raise InputFormatError(path, 1, f"'label' must be an integer, got {label!r:.40}")
        source["label"] = label
        if label in ACTIONS:
            source["action"] = " ".join(ACTIONS[label])
    return SkeletonSequence(np.arange(len(frames)) / FPS, positions, state, source)
