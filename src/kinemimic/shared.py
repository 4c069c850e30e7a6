"""Where the shared reference data lives: ``$KINEMIMIC_SHARED``, else ``../shared`` beside the checkout."""

from __future__ import annotations

import os
from pathlib import Path

#: the shared skeleton recordings: each dataset's folder under ``data`` and the pattern of its files
RECORDINGS = {"msrc12": "*.csv", "utkinect": "joints_*.txt", "msr-action3d": "*_skeleton3D.txt"}


def recordings(root: Path, dataset: str) -> list[Path]:
    """The recordings of ``dataset`` (a key of :data:`RECORDINGS`) in the shared folder ``root``, sorted."""
    return sorted((root / "data" / dataset).glob(RECORDINGS[dataset]))


def recordings_of(datasets: list[str]) -> dict[str, list[Path]]:
    """Each of ``datasets`` (keys of :data:`RECORDINGS`) and its recordings in the shared folder; raises
    LookupError, with a one-line reason, when the folder is absent or a dataset unknown."""
    root = shared_dir()
    if root is None:
        raise LookupError("shared data folder not found")
    if unknown := [ds for ds in datasets if ds not in RECORDINGS]:
        raise LookupError(f"unknown dataset {', '.join(unknown)} (one of {', '.join(RECORDINGS)})")
    return {ds: recordings(root, ds) for ds in datasets}


def shared_dir() -> Path | None:
    """The shared data folder, or None when it is absent."""
    env = os.environ.get("KINEMIMIC_SHARED")
    if env:
        p = Path(env)
        return p if p.is_dir() else None
    here = Path(__file__).resolve()
    for parent in here.parents:
        cand = parent.parent / "shared"
        if (parent / "pyproject.toml").exists() and cand.is_dir():
            return cand
    cand = Path.cwd().parent / "shared"
    return cand if cand.is_dir() else None
