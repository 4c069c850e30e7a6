"""Joint tables: how each format's joints map onto the 20 Kinect SDK v1 joints of :mod:`kinemimic.skeleton`.

A table is a tuple of 20 source indices, one per Kinect v1 joint in SDK order: ``table[int(Joint.HEAD)]`` is the
index of the format's head joint. Source joints the table does not name are unused. Adding a format is a table
here and a parser that yields the format's own joint array.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from kinemimic.skeleton import N_JOINTS, Joint

__all__ = ["KINECT_V1", "KINECT_V2", "KINECT_V2_NAMES", "remap"]

#: Kinect v1 data already in SDK order (MSRC-12, UTKinect, N-UCLA): the identity.
KINECT_V1: tuple[int, ...] = tuple(range(N_JOINTS))

#: Kinect v2 ``JointType`` names, index = the v2 joint number (25 joints).
KINECT_V2_NAMES: tuple[str, ...] = (
    "SpineBase", "SpineMid", "Neck", "Head",
    "ShoulderLeft", "ElbowLeft", "WristLeft", "HandLeft",
    "ShoulderRight", "ElbowRight", "WristRight", "HandRight",
    "HipLeft", "KneeLeft", "AnkleLeft", "FootLeft",
    "HipRight", "KneeRight", "AnkleRight", "FootRight",
    "SpineShoulder", "HandTipLeft", "ThumbLeft", "HandTipRight", "ThumbRight",
)  # fmt: skip

_V2 = {n: i for i, n in enumerate(KINECT_V2_NAMES)}

#: Kinect v2 (25 joints) -> v1: SpineBase is HipCenter, SpineMid is Spine, SpineShoulder is ShoulderCenter;
#: the limbs and the head keep their names. Neck, the hand tips and the thumbs are unused.
KINECT_V2: tuple[int, ...] = tuple(
    _V2[
        {
            Joint.HIP_CENTER: "SpineBase",
            Joint.SPINE: "SpineMid",
            Joint.SHOULDER_CENTER: "SpineShoulder",
        }.get(j, "".join(w.capitalize() for w in j.name.split("_")))
    ]
    for j in Joint
)


def remap(a: NDArray[np.generic], table: tuple[int, ...], axis: int = 1) -> NDArray[np.generic]:
    """``a`` with its joint axis ``axis`` taken through ``table``: the 20 Kinect v1 joints in SDK order."""
    if len(table) != N_JOINTS:
        raise ValueError(f"a joint table has {N_JOINTS} entries, got {len(table)}")
    return np.take(a, np.asarray(table, dtype=np.intp), axis=axis)
