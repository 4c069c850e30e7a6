"""Batch jobs: which recordings, where their outputs go, and whether a job is already done.

A job is one recording x robot x mode. Its outputs in the batch folder ``DIR``:

- ``DIR/motions/<rel>.<robot>.<mode>.npz``: the motion, ``<rel>`` the recording's path from the parent of the
  input folder it was found under (so ``batch data/ntu-rgbd`` writes ``motions/ntu-rgbd/...``);
- ``DIR/.state/<rel>.<robot>.<mode>.json``: the job's table row and its key, written after the motion.

The key is a SHA-256 of the recording's content and of the settings (robot, mode, pipeline options, simulate,
seed, body, kinemimic version). A job is done when its state file holds the same key (and its motion exists,
for a row without error); anything else is done again. Every file is written atomically.
"""

from __future__ import annotations

import glob
import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from kinemimic.errors import ConfigError

__all__ = ["RECORDING_SUFFIXES", "Job", "discover", "file_hash", "job_key", "load_record", "sweep_temporaries"]

#: File suffixes taken from folders (explicit files are taken whatever their name).
RECORDING_SUFFIXES = (".csv", ".txt", ".bvh", ".skeleton", ".json")

#: Files in dataset folders that sit beside recordings but are not ones (lower-case name prefixes).
_COMPANIONS = ("actionlabel", "readme", "license")


@dataclass(frozen=True)
class Job:
    """One recording (``path``; ``rel`` its mirrored path; ``dataset`` the first folder below the input folder,
    or the input folder's name for a recording directly in it) for one ``robot`` in one ``mode``."""

    path: str
    rel: str
    dataset: str
    robot: str
    mode: str

    @property
    def stem(self) -> str:
        return f"{self.rel}.{Path(self.robot).name}.{self.mode}"

    def motion_path(self, out: Path) -> Path:
        return out / "motions" / f"{self.stem}.npz"

    def record_path(self, out: Path) -> Path:
        return out / ".state" / f"{self.stem}.json"


def _is_recording(p: Path) -> bool:
    name = p.name.lower()
    return (
        p.is_file()
        and not name.startswith(".")
        and p.suffix.lower() in RECORDING_SUFFIXES
        and not name.startswith(_COMPANIONS)
    )


def _walk(folder: Path) -> list[Path]:
    out = []
    for root, dirs, files in os.walk(folder):
        dirs[:] = sorted(d for d in dirs if not d.startswith("."))
        out.extend(Path(root) / f for f in sorted(files) if _is_recording(Path(root) / f))
    return out


def _glob_base(pattern: str) -> Path:
    parts = Path(pattern).parts
    base: list[str] = []
    for part in parts:
        if glob.has_magic(part):
            break
        base.append(part)
    return Path(*base) if base else Path(".")


def discover(inputs: list[str]) -> list[tuple[Path, str]]:
    """``[(path, rel), ...]``: every recording under ``inputs`` (files, folders searched recursively, globs),
    each once, in a stable order. ``rel`` (POSIX) is the path from the parent of the folder it was found in (a
    file given on its own: its parent folder's name and its name). Raises ConfigError for an input that
    matches nothing."""
    found: dict[str, tuple[Path, str]] = {}
    for spec in inputs:
        p = Path(spec)
        if glob.has_magic(spec):
            base = _glob_base(spec)
            hits = [Path(h) for h in sorted(glob.glob(spec, recursive=True))]
            files: list[tuple[Path, Path]] = []
            for h in hits:
                if h.is_dir():
                    files.extend((f, base) for f in _walk(h))
                elif _is_recording(h):
                    files.append((h, base))
            if not hits:
                raise ConfigError(f"input {spec!r}: matches no file")
        elif p.is_dir():
            files = [(f, p) for f in _walk(p)]
        elif p.exists():
            files = [(p, p.parent)]
        else:
            raise ConfigError(f"input {spec!r}: no such file or folder")
        for f, base in files:
            anchor = base.resolve().parent
            try:
                rel = f.resolve().relative_to(anchor).as_posix()
            except ValueError:
                rel = f"{f.parent.name}/{f.name}"
            found.setdefault(str(f.resolve()), (f, rel))
    rels: dict[str, str] = {}
    for f, rel in found.values():
        if rel in rels and rels[rel] != str(f.resolve()):
            raise ConfigError(f"inputs {rels[rel]} and {f} would both be written as {rel}")
        rels[rel] = str(f.resolve())
    return sorted(found.values(), key=lambda x: x[1])


def file_hash(path: str | Path) -> str:
    """SHA-256 (hex) of the file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def job_key(content_hash: str, settings: dict[str, Any]) -> str:
    """The key of a job: its recording's content hash and its settings (a JSON-able dict)."""
    text = json.dumps({"input": content_hash, "settings": settings}, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def load_record(job: Job, out: Path) -> dict[str, Any] | None:
    """The stored row of ``job`` (with ``key``), or None when there is none or it cannot be read."""
    try:
        rec = json.loads(job.record_path(out).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return rec if isinstance(rec, dict) else None


def sweep_temporaries(out: Path) -> int:
    """Remove temporary files an interrupted writer left under ``out/motions`` and ``out/.state`` (names
    ``.<target>.<random><suffix>``, as :mod:`kinemimic.atomic` makes them); returns how many."""
    n = 0
    for sub in ("motions", ".state", "report"):
        for root, _dirs, files in os.walk(out / sub):
            for f in files:
                if f.startswith(".") and f.count(".") >= 3:
                    try:
                        (Path(root) / f).unlink()
                        n += 1
                    except FileNotFoundError:
                        pass
    for f in out.glob(".*"):
        if f.is_file() and f.name.count(".") >= 3:
            f.unlink(missing_ok=True)
            n += 1
    return n
