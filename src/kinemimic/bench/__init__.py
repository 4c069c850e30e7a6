"""Measuring kinemimic: speed and fidelity against a per-frame optimization baseline (:mod:`.speed`,
:mod:`.baseline`) and the segment-direction fidelity of a motion (:mod:`.metrics`)."""

from kinemimic.bench.speed import (
    LIMB_GROUPS,
    LIMB_SEGMENTS,
    BenchSettings,
    StructuralFloor,
    format_table,
    load_robot,
    numpy_floor_args,
    numpy_floor_frame,
    run,
)

__all__ = [
    "LIMB_GROUPS",
    "LIMB_SEGMENTS",
    "BenchSettings",
    "StructuralFloor",
    "format_table",
    "load_robot",
    "numpy_floor_args",
    "numpy_floor_frame",
    "run",
]
