"""Where the shared reference data lives: ``$KINEMIMIC_SHARED``, else ``../shared`` beside the checkout."""

from __future__ import annotations

import os
from pathlib import Path

#: the shared skeleton recordings: each dataset's folder under ``data`` and the pattern of its files
RECORDINGS = {"msrc12": "*.csv", "utkinect": "joints_*.txt", "msr-action3d": "*_skeleton3D.txt"}


def recordings(root: Path, dataset: str) -> list[Path]:
    """The recordings of ``dataset`` (a key of :data:`RECORDINGS`) in the shared folder ``root``, sorted."""
    return sorted((root / "data" / dataset).glob(RECORDINGS[dataset]))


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
