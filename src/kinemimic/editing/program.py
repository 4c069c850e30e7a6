"""Programs: a sequence of clips with pauses, as a small text file (``NAME.program``).

The format, one step a line; ``#`` starts a comment; blank lines are ignored::

    # wave, bow, wave back
    kinemimic-program 1          optional first line: the format version
    blend 0.4                    the blend (s) into each following clip (default 0.5)
    clip wave                    a clip of the library, by name
    pause 1.5                    hold the last pose 1.5 s
    clip bow speed=0.8 mirror    options: speed=X (X times as fast), mirror, blend=S (this join only)
    clip wave pause=0.5          pause=S: a pause after this clip

Numbers are seconds (``speed`` a factor). :func:`parse_program` reports the first fault as
:class:`~kinemimic.errors.InputFormatError` with its line number; :func:`validate` also checks that every clip
is in the library and for the robot. :func:`expand` turns a program into one motion: each clip (sped, mirrored),
each pause a held pose, every join the smooth blend of :func:`kinemimic.editing.ops.concat`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from kinemimic.atomic import atomic_path
from kinemimic.editing import ops
from kinemimic.editing.library import ClipLibrary, LibraryError, check_name
from kinemimic.errors import InputFormatError
from kinemimic.motion import Motion

PROGRAM_VERSION = 1
DEFAULT_BLEND_S = 0.5
HEADER = "kinemimic-program"


@dataclass(frozen=True)
class Step:
    """One step: a ``clip`` (name, with ``speed``, ``mirror``, ``blend_s`` None = the program's) or a pause
    (``clip`` None, ``pause_s`` > 0). ``line`` is where it was read (0 when built in code)."""

    clip: str | None = None
    speed: float = 1.0
    mirror: bool = False
    blend_s: float | None = None
    pause_s: float = 0.0
    line: int = 0


@dataclass(frozen=True)
class Program:
    """Steps in order and the default ``blend_s`` of the joins."""

    steps: tuple[Step, ...]
    blend_s: float = DEFAULT_BLEND_S

    @property
    def clips(self) -> list[str]:
        return [s.clip for s in self.steps if s.clip is not None]


def _number(path: Any, line: int, key: str, text: str, positive: bool) -> float:
    try:
        v = float(text)
    except ValueError:
        raise InputFormatError(path, line, f"{key} {text!r}: not a number") from None
    if not math.isfinite(v) or v < 0 or (positive and v == 0):
        raise InputFormatError(path, line, f"{key} {text!r}: must be {'> 0' if positive else '>= 0'}")
    return v


def parse_program(text: str, path: str | Path = "<program>") -> Program:
    """The program in ``text``; a fault raises :class:`InputFormatError` naming ``path`` and the line."""
    steps: list[Step] = []
    blend = DEFAULT_BLEND_S
    seen_step = False
    for i, raw in enumerate(text.splitlines(), 1):
        words = raw.split("#", 1)[0].split()
        if not words:
            continue
        key, rest = words[0], words[1:]
        if key == HEADER:
            if seen_step or steps or len(rest) != 1 or rest[0] != str(PROGRAM_VERSION):
                raise InputFormatError(path, i, f"'{HEADER} {PROGRAM_VERSION}' must be the first line, as is")
            continue
        if key == "blend":
            if len(rest) != 1:
                raise InputFormatError(path, i, "blend takes one number of seconds")
            blend = _number(path, i, "blend", rest[0], positive=False)
            continue
        seen_step = True
        if key == "pause":
            if len(rest) != 1:
                raise InputFormatError(path, i, "pause takes one number of seconds")
            steps.append(Step(pause_s=_number(path, i, "pause", rest[0], positive=True), line=i))
            continue
        if key != "clip":
            raise InputFormatError(path, i, f"{key!r}: a line is 'clip NAME [options]', 'pause S' or 'blend S'")
        if not rest:
            raise InputFormatError(path, i, "clip needs a name")
        try:
            name = check_name(rest[0])
        except LibraryError as exc:
            raise InputFormatError(path, i, str(exc)) from None
        kw: dict[str, Any] = {}
        pause = 0.0
        for opt in rest[1:]:
            k, eq, v = opt.partition("=")
            if k == "mirror" and not eq:
                kw["mirror"] = True
            elif k == "speed" and eq:
                kw["speed"] = _number(path, i, "speed", v, positive=True)
            elif k == "blend" and eq:
                kw["blend_s"] = _number(path, i, "blend", v, positive=False)
            elif k == "pause" and eq:
                pause = _number(path, i, "pause", v, positive=True)
            else:
                raise InputFormatError(path, i, f"option {opt!r}: options are speed=X, mirror, blend=S, pause=S")
        steps.append(Step(clip=name, line=i, **kw))
        if pause:
            steps.append(Step(pause_s=pause, line=i))
    if not any(s.clip for s in steps):
        raise InputFormatError(path, None, "the program names no clip")
    return Program(tuple(steps), blend)


def load_program(path: str | Path) -> Program:
    """Read a program file (see the module docstring)."""
    path = Path(path)
    if not path.is_file():
        raise InputFormatError(path, None, "no such file")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise InputFormatError(path, None, "not a text file (a program is UTF-8 text)") from None
    return parse_program(text, path)


def format_program(program: Program) -> str:
    """The text of ``program``; ``parse_program(format_program(p)) == p`` up to line numbers."""
    out = [f"{HEADER} {PROGRAM_VERSION}", f"blend {program.blend_s:g}"]
    for s in program.steps:
        if s.clip is None:
            out.append(f"pause {s.pause_s:g}")
            continue
        words = ["clip", check_name(s.clip)]
        if s.speed != 1.0:
            words.append(f"speed={s.speed:g}")
        if s.mirror:
            words.append("mirror")
        if s.blend_s is not None:
            words.append(f"blend={s.blend_s:g}")
        out.append(" ".join(words))
    return "\n".join(out) + "\n"


def save_program(program: Program, path: str | Path) -> Path:
    """Write ``program`` atomically."""
    path = Path(path)
    with atomic_path(path, suffix=".program") as tmp:
        tmp.write_text(format_program(program), encoding="utf-8")
    return path


def validate(program: Program, library: ClipLibrary, robot: Any, path: str | Path = "<program>") -> list[Motion]:
    """The clips' motions in program order, each checked to be in ``library`` and for ``robot``; the first
    fault is an :class:`InputFormatError` at the step's line."""
    out = []
    for s in program.steps:
        if s.clip is None:
            continue
        try:
            out.append(library.load_motion(s.clip, robot))
        except LibraryError as exc:
            raise InputFormatError(path, s.line or None, str(exc)) from None
        except InputFormatError as exc:
            raise InputFormatError(path, s.line or None, f"clip {s.clip!r}: {exc.reason}") from None
    return out


def _hold(m: Motion, seconds: float) -> Motion:
    """``seconds`` of ``m``'s last pose at its frame rate (at least one frame)."""
    n = max(1, int(round(seconds * m.fps)))
    q = np.repeat(m.q[-1:], n, axis=0)
    return Motion(
        t=np.arange(n) / m.fps, q=q, joint_names=m.joint_names, fps=m.fps, robot=m.robot, mode=m.mode,
        stability=np.repeat(m.stability[-1:], n), com=np.repeat(m.com[-1:], n, axis=0), source=m.source,
    )  # fmt: skip


def expand(
    program: Program, library: ClipLibrary, robot: Any, path: str | Path = "<program>"
) -> tuple[Motion, list[str]]:
    """One motion playing the whole program (see the module docstring) and notes (e.g. a speed-up slowed to the
    velocity limits). A clip at another frame rate than the first is resampled to the first's."""
    motions = validate(program, library, robot, path)
    notes: list[str] = []
    out: Motion | None = None
    k = 0
    fps = motions[0].fps
    for s in program.steps:
        if s.clip is None:
            if out is not None:
                out = ops.concat(out, _hold(out, s.pause_s), 0.0)
            continue
        m = motions[k]
        k += 1
        if m.fps != fps:
            m = ops.resample(m, fps)
        if s.mirror:
            m = ops.mirror(m, robot)
        if s.speed != 1.0:
            res = ops.speed(m, s.speed, robot)
            m = res.motion
            notes += [f"line {s.line}: {n}" for n in res.notes]
        if out is None:
            out = m
        else:
            blend = program.blend_s if s.blend_s is None else s.blend_s
            out = ops.concat(out, m, min(blend, m.duration_s))
    assert out is not None
    return out, notes


def is_program(path: str | Path) -> bool:
    """True when ``path`` names a program file (it ends in ``.program``)."""
    return Path(path).suffix == ".program"


def default_library(path: str | Path) -> Path:
    """The library a program file belongs to: the folder above ``programs/`` when it lies in one, else the
    program's own folder."""
    parent = Path(path).resolve().parent
    return parent.parent if parent.name == "programs" else parent


def program_motion(path: str | Path, library: str | Path | None = None, robot: Any = None) -> tuple[Motion, list[str]]:
    """Load the program at ``path`` and expand it with the clips of ``library`` (default
    :func:`default_library`) into one motion for ``robot`` (default: the first clip's robot)."""
    from kinemimic.robot import RobotModel

    prog = load_program(path)
    root = Path(library) if library is not None else default_library(path)
    if not (root / "clips").is_dir():
        raise InputFormatError(path, None, f"no clip library at {root} (give the library folder)")
    lib = ClipLibrary(root)
    if robot is None:
        first = next(s for s in prog.steps if s.clip is not None)
        try:
            robot = RobotModel.load(lib.load_motion(str(first.clip)).robot)
        except (LibraryError, InputFormatError) as exc:
            raise InputFormatError(path, first.line or None, f"clip {first.clip!r}: {exc}") from None
    elif isinstance(robot, str):
        robot = RobotModel.load(robot)
    return expand(prog, lib, robot, path)
