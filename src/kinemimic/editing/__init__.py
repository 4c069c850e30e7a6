"""The motion editing core, shared by ``kinemimic edit``, ``kinemimic play PROGRAM`` and the studio page.

- :mod:`~kinemimic.editing.ops`: pure edits of a :class:`~kinemimic.motion.Motion` (trim, split, delete a
  range, speed within the velocity limits, mirror, concat with a smooth blend, keyframes, joint-group masks)
  and the limit checks;
- :mod:`~kinemimic.editing.library`: the clip library folder (clips, programs, trash), confined to its folder;
- :mod:`~kinemimic.editing.session`: an edit session on one clip with undo, redo and a crash-proof journal;
- :mod:`~kinemimic.editing.program`: programs (clips and pauses in a small text file);
- :mod:`~kinemimic.editing.check`: the physics check (falls, low COM margin, self-collisions, limits) and
  "make it stand".
"""

from kinemimic.editing.check import CheckReport, Mark, StandResult, check, make_it_stand
from kinemimic.editing.library import (
    ClipInfo,
    ClipLibrary,
    LibraryError,
    Scan,
    check_name,
    load_skeleton,
    save_skeleton,
)
from kinemimic.editing.ops import (
    GROUP_NAMES,
    EditError,
    LimitHit,
    Retimed,
    concat,
    delete_range,
    group_mask,
    joint_groups,
    joint_velocity,
    keyframe,
    keyframe_windows,
    limit_hits,
    mirror,
    resample,
    speed,
    split,
    trim,
    velocity_limit_hits,
)
from kinemimic.editing.program import Program, Step, expand, load_program, parse_program, save_program, validate
from kinemimic.editing.session import Change, EditSession

__all__ = [
    "GROUP_NAMES",
    "Change",
    "CheckReport",
    "ClipInfo",
    "ClipLibrary",
    "EditError",
    "EditSession",
    "LibraryError",
    "LimitHit",
    "Mark",
    "Program",
    "Retimed",
    "Scan",
    "StandResult",
    "Step",
    "check",
    "check_name",
    "concat",
    "delete_range",
    "expand",
    "group_mask",
    "joint_groups",
    "joint_velocity",
    "keyframe",
    "keyframe_windows",
    "limit_hits",
    "load_program",
    "load_skeleton",
    "make_it_stand",
    "mirror",
    "resample",
    "parse_program",
    "save_program",
    "save_skeleton",
    "speed",
    "split",
    "trim",
    "validate",
    "velocity_limit_hits",
]
