"""The clip library: a folder of clips and programs, read and written only inside it.

Layout (every name is a clip or program name, see :func:`check_name`)::

    LIBRARY/
      clips/NAME/motion.npz      the motion (kinemimic's motion file), always the clip as it stands
      clips/NAME/skeleton.npz    optional: the skeleton sequence it came from (see save_skeleton)
      clips/NAME/thumbnail.png   optional
      clips/NAME/meta.json       {"name", "robot", "source", "created", "edited", "duration_s", "frames", ...}
      clips/NAME/base.npz        the motion the edit journal starts from (written by an edit session)
      clips/NAME/journal.jsonl   the edit journal (see kinemimic.editing.session)
      clips/NAME/assets/         motions an edit refers to (a clip joined on), by content hash
      programs/NAME.program      programs (see kinemimic.editing.program)
      trash/NAME-YYYYmmddTHHMMSS/   deleted clips

A clip whose files cannot be read is reported by :meth:`ClipLibrary.scan` and left as it is; the others load.
A name that could leave the folder (a separator, ``..``, a leading dot, an absolute path) raises
:class:`LibraryError` before any file is touched, and every path is checked to resolve inside the library.
"""

from __future__ import annotations

import json
import re
import shutil
import time
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from kinemimic.atomic import atomic_path
from kinemimic.errors import ConfigError, InputFormatError
from kinemimic.motion import Motion
from kinemimic.skeleton import SkeletonSequence

NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")
CLIP_FILES = (
    "motion.npz",
    "skeleton.npz",
    "thumbnail.png",
    "meta.json",
    "base.npz",
    "journal.jsonl",
    "journal.broken.jsonl",
)
PROGRAM_SUFFIX = ".program"
SKELETON_FORMAT_VERSION = 1


class LibraryError(ConfigError):
    """A library request that cannot be served: a bad or escaping name, a missing or existing clip."""


def check_name(name: str, what: str = "clip") -> str:
    """``name`` when it is a valid clip/program name: 1-64 characters of letters, digits, ``_ . -``, starting
    with a letter or digit, not ending in ``.`` and without ``..``; else :class:`LibraryError`."""
    if not isinstance(name, str) or not NAME_RE.match(name) or ".." in name or name.endswith("."):
        raise LibraryError(
            f"{what} name {name!r}: use 1-64 letters, digits, '_', '.' or '-' (no path separators or '..')"
        )
    return name


def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


def read_motion(path: str | Path) -> Motion:
    """:meth:`Motion.load`, with any fault of the file (its ``meta`` not JSON, an array of the wrong kind) an
    :class:`InputFormatError` naming it."""
    try:
        return Motion.load(path)
    except InputFormatError:
        raise
    except (ValueError, TypeError, KeyError, OSError, EOFError, zipfile.BadZipFile) as exc:
        raise InputFormatError(path, None, f"not a kinemimic motion file ({type(exc).__name__}: {exc})") from None


# ------------------------------------------------------------------------------------------------ skeleton file


def save_skeleton(seq: SkeletonSequence, path: str | Path) -> Path:
    """Write a skeleton sequence as ``.npz`` (``t`` (T,) s, ``positions`` (T, 20, 3) m camera frame, ``state``
    (T, 20) int8, ``body_id``, ``source`` JSON, ``format_version``), atomically."""
    path = Path(path)
    src = json.dumps({k: v for k, v in dict(seq.source).items()}, default=str)
    with atomic_path(path, suffix=".npz") as tmp:
        with tmp.open("wb") as fh:
            np.savez_compressed(
                fh,
                format_version=np.int64(SKELETON_FORMAT_VERSION),
                t=seq.t,
                positions=seq.positions,
                state=seq.state,
                body_id=np.int64(seq.body_id),
                source=np.array(src),
            )
    return path


def load_skeleton(path: str | Path) -> SkeletonSequence:
    """Read a file written by :func:`save_skeleton`; faults raise :class:`InputFormatError`."""
    path = Path(path)
    if not path.is_file() or not zipfile.is_zipfile(path):
        raise InputFormatError(path, None, "not a kinemimic skeleton file (not a .npz archive)")
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
        if int(data["format_version"]) != SKELETON_FORMAT_VERSION:
            raise InputFormatError(path, None, f"skeleton format_version {int(data['format_version'])} not supported")
        source = json.loads(str(data.get("source", "{}")))
        return SkeletonSequence(data["t"], data["positions"], data["state"], source, int(data.get("body_id", 0)))
    except InputFormatError:
        raise
    except (KeyError, ValueError, OSError, zipfile.BadZipFile, EOFError) as exc:
        raise InputFormatError(path, None, f"not a kinemimic skeleton file ({exc})") from None


# ------------------------------------------------------------------------------------------------- the library


@dataclass(frozen=True)
class ClipInfo:
    """One clip as listed: its ``name``, ``meta`` (meta.json, or what the motion file says when it is
    missing), whether it has a ``skeleton`` and a ``thumbnail``."""

    name: str
    meta: dict[str, Any]
    skeleton: bool
    thumbnail: bool

    @property
    def duration_s(self) -> float:
        return float(self.meta.get("duration_s", 0.0))

    @property
    def robot(self) -> str:
        return str(self.meta.get("robot", ""))


@dataclass
class Scan:
    """:meth:`ClipLibrary.scan`: the readable ``clips``, the ``programs`` (names), and ``problems``: one line
    per clip or file that could not be read (``name: reason``)."""

    clips: list[ClipInfo] = field(default_factory=list)
    programs: list[str] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)


class ClipLibrary:
    """A library folder (created when missing). All reads and writes stay inside ``root``."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root).expanduser().resolve()
        for sub in ("clips", "programs", "trash"):
            (self.root / sub).mkdir(parents=True, exist_ok=True)

    # ------------------------------------------------------------------------------------------ confinement

    def _inside(self, p: Path) -> Path:
        r = p.resolve()
        if r != self.root and not r.is_relative_to(self.root):
            raise LibraryError(f"{p}: outside the library {self.root}")
        return r

    def clip_dir(self, name: str) -> Path:
        """The folder of clip ``name`` (checked; it may not exist yet)."""
        return self._inside(self.root / "clips" / check_name(name))

    def clip_file(self, name: str, file: str) -> Path:
        """The path of ``file`` (one of :data:`CLIP_FILES`, or ``assets/HASH.npz``) in clip ``name``."""
        if file not in CLIP_FILES and not re.match(r"^assets/[0-9a-f]{16,64}\.npz$", file):
            raise LibraryError(f"clip file {file!r}: not a clip file")
        return self._inside(self.clip_dir(name) / file)

    def program_path(self, name: str) -> Path:
        """The path of program ``name`` (``programs/NAME.program``; a trailing ``.program`` is accepted)."""
        if isinstance(name, str) and name.endswith(PROGRAM_SUFFIX):
            name = name[: -len(PROGRAM_SUFFIX)]
        return self._inside(self.root / "programs" / (check_name(name, "program") + PROGRAM_SUFFIX))

    # -------------------------------------------------------------------------------------------- listing

    def exists(self, name: str) -> bool:
        return self.clip_file(name, "motion.npz").is_file()

    def names(self) -> list[str]:
        """Names of the clip folders (readable or not), sorted."""
        d = self.root / "clips"
        return sorted(p.name for p in d.iterdir() if p.is_dir() and NAME_RE.match(p.name) and ".." not in p.name)

    def scan(self) -> Scan:
        """Every clip and program; a clip that cannot be read goes to ``problems`` and stays on disk."""
        out = Scan()
        for name in self.names():
            try:
                out.clips.append(self.info(name))
            except (InputFormatError, LibraryError, OSError) as exc:
                out.problems.append(f"{name}: {exc}")
        progs = self.root / "programs"
        out.programs = sorted(p.stem for p in progs.glob("*" + PROGRAM_SUFFIX) if NAME_RE.match(p.stem))
        return out

    def info(self, name: str) -> ClipInfo:
        """The clip's listing; its motion file is opened and checked, a broken ``meta.json`` is an error."""
        mpath = self.clip_file(name, "motion.npz")
        if not mpath.is_file():
            raise LibraryError(f"clip {name!r}: no motion.npz")
        meta_path = self.clip_file(name, "meta.json")
        meta: dict[str, Any] = {}
        if meta_path.is_file():
            try:
                meta = json.loads(meta_path.read_text())
            except (json.JSONDecodeError, UnicodeDecodeError) as exc:
                raise InputFormatError(meta_path, None, f"not JSON ({exc})") from None
            if not isinstance(meta, dict):
                raise InputFormatError(meta_path, None, "not a JSON object")
        m = read_motion(mpath)
        meta = {**meta, "name": name, "robot": m.robot, "duration_s": round(m.duration_s, 4), "frames": len(m)}
        meta.setdefault("fps", m.fps)
        return ClipInfo(
            name=name,
            meta=meta,
            skeleton=self.clip_file(name, "skeleton.npz").is_file(),
            thumbnail=self.clip_file(name, "thumbnail.png").is_file(),
        )

    # ------------------------------------------------------------------------------------------- reading

    def load_motion(self, name: str, robot: Any = None) -> Motion:
        """The clip's motion; with ``robot``, a clip of other joints is an :class:`InputFormatError`."""
        path = self.clip_file(name, "motion.npz")
        if not path.is_file():
            raise LibraryError(f"clip {name!r} is not in the library")
        m = read_motion(path)
        if robot is not None and m.joint_names != tuple(robot.joint_names):
            raise InputFormatError(path, None, f"clip {name!r} is for robot {m.robot!r}, not {robot.name!r}")
        return m

    def load_skeleton(self, name: str) -> SkeletonSequence | None:
        """The skeleton the clip came from, or None when it has none."""
        path = self.clip_file(name, "skeleton.npz")
        return load_skeleton(path) if path.is_file() else None

    def meta(self, name: str) -> dict[str, Any]:
        return self.info(name).meta

    def thumbnail(self, name: str) -> bytes | None:
        path = self.clip_file(name, "thumbnail.png")
        return path.read_bytes() if path.is_file() else None

    # ------------------------------------------------------------------------------------------- writing

    def save_clip(
        self,
        name: str,
        motion: Motion,
        *,
        skeleton: SkeletonSequence | None = None,
        thumbnail_png: bytes | None = None,
        source: str | None = None,
        meta: dict[str, Any] | None = None,
        overwrite: bool = False,
    ) -> ClipInfo:
        """Add clip ``name`` (or replace it with ``overwrite``, which also drops its edit journal). Each file is
        written atomically."""
        d = self.clip_dir(name)
        if self.exists(name) and not overwrite:
            raise LibraryError(f"clip {name!r} exists already")
        d.mkdir(parents=True, exist_ok=True)
        for stale in ("base.npz", "journal.jsonl"):
            self.clip_file(name, stale).unlink(missing_ok=True)
        motion.save(self.clip_file(name, "motion.npz"))
        if skeleton is not None:
            save_skeleton(skeleton, self.clip_file(name, "skeleton.npz"))
        if thumbnail_png is not None:
            self.write_thumbnail(name, thumbnail_png)
        now = _now()
        info = {
            **(meta or {}),
            "name": name,
            "robot": motion.robot,
            "source": source if source is not None else motion.source,
            "created": now,
            "edited": now,
        }
        self._write_meta(name, info)
        return self.info(name)

    def save_motion(self, name: str, motion: Motion) -> None:
        """Replace the clip's motion (an edit), updating ``edited`` in its meta."""
        if not self.exists(name):
            raise LibraryError(f"clip {name!r} is not in the library")
        motion.save(self.clip_file(name, "motion.npz"))
        self.update_meta(name, edited=_now())

    def write_thumbnail(self, name: str, png: bytes) -> None:
        if not png.startswith(b"\x89PNG\r\n\x1a\n"):
            raise LibraryError(f"clip {name!r}: the thumbnail is not a PNG")
        with atomic_path(self.clip_file(name, "thumbnail.png"), suffix=".png") as tmp:
            tmp.write_bytes(png)

    def update_meta(self, name: str, **fields: Any) -> None:
        path = self.clip_file(name, "meta.json")
        try:
            meta = json.loads(path.read_text()) if path.is_file() else {}
        except (json.JSONDecodeError, UnicodeDecodeError):
            meta = {}
        if not isinstance(meta, dict):
            meta = {}
        meta.update(fields)
        self._write_meta(name, meta)

    def _write_meta(self, name: str, meta: dict[str, Any]) -> None:
        with atomic_path(self.clip_file(name, "meta.json"), suffix=".json") as tmp:
            tmp.write_text(json.dumps(meta, indent=1, default=str) + "\n")

    def delete(self, name: str) -> Path:
        """Move the clip to ``trash/`` (nothing is erased); returns where it went."""
        d = self.clip_dir(name)
        if not d.is_dir():
            raise LibraryError(f"clip {name!r} is not in the library")
        dest = self._inside(self.root / "trash" / f"{name}-{time.strftime('%Y%m%dT%H%M%S', time.gmtime())}")
        k = 1
        while dest.exists():
            dest = self._inside(dest.with_name(f"{dest.name.split('~')[0]}~{k}"))
            k += 1
        shutil.move(str(d), str(dest))
        return dest

    def rename(self, old: str, new: str) -> None:
        src, dst = self.clip_dir(old), self.clip_dir(new)
        if not src.is_dir():
            raise LibraryError(f"clip {old!r} is not in the library")
        if dst.exists():
            raise LibraryError(f"clip {new!r} exists already")
        src.rename(dst)
        self.update_meta(new, name=new, edited=_now())
