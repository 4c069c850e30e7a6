"""An edit session on one clip of a library: apply edits, undo and redo, and a journal that survives a crash.

The journal (``clips/NAME/journal.jsonl``) is append-only JSON lines, each flushed and fsync'ed before the edit
is taken as done::

    {"v": 1, "kind": "op", "op": "trim", "params": {"start": 0.5, "end": 3.0}, "ts": "..."}
    {"v": 1, "kind": "undo", "ts": "..."}
    {"v": 1, "kind": "redo", "ts": "..."}

It replays on ``base.npz`` (the clip when the journal began). Opening a session replays it, so a closed tab or
a crashed server loses nothing; the clip's ``motion.npz`` is rewritten after every change and on opening.
A torn last line (a crash while writing it) is dropped and reported in :attr:`EditSession.problems`.
:meth:`EditSession.flatten` makes the current motion the new base and empties the journal.

Ops (name -> parameters, all JSON values; times in s, angles in rad):
``trim`` (start, end), ``delete_range`` (start, end, blend_s=0), ``split_keep`` (t, part "first"/"second"),
``speed`` (x), ``mirror`` (groups=None), ``concat`` (clip | asset, blend_s), ``keyframe`` (t, pose {joint: rad},
window_s=0.5, groups=None), ``replace`` (asset: a whole motion, e.g. from "make it stand").
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from kinemimic.editing import ops
from kinemimic.editing.library import ClipLibrary, LibraryError, read_motion
from kinemimic.errors import InputFormatError
from kinemimic.motion import Motion

JOURNAL_VERSION = 1


@dataclass(frozen=True)
class Change:
    """What :meth:`EditSession.apply` did: the new ``motion`` and ``notes`` (where the edit had to give way,
    e.g. a speed-up slowed to the velocity limits)."""

    motion: Motion
    notes: tuple[str, ...] = ()


def motion_bytes(m: Motion) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, t=m.t, q=m.q)
    return buf.getvalue()


class EditSession:
    """Edits of clip ``name`` of ``library`` for ``robot`` (its :class:`~kinemimic.robot.RobotModel`).

    :attr:`motion` is the current state; :meth:`apply` runs an op (see the module docstring), :meth:`undo` /
    :meth:`redo` step through the history. Each is journalled before it returns.
    """

    def __init__(self, library: ClipLibrary, name: str, robot: Any) -> None:
        self.library = library
        self.name = name
        self.robot = robot
        self.problems: list[str] = []
        self._undo: list[Motion] = []
        self._redo: list[Motion] = []
        self._ops: list[tuple[str, dict[str, Any]]] = []  # the edits that made the current motion
        self._undone_ops: list[tuple[str, dict[str, Any]]] = []
        motion_path = library.clip_file(name, "motion.npz")
        if not motion_path.is_file():
            raise LibraryError(f"clip {name!r} is not in the library")
        self._journal = library.clip_file(name, "journal.jsonl")
        base_path = library.clip_file(name, "base.npz")
        if not base_path.is_file():
            m = library.load_motion(name, robot)
            m.save(base_path)
            self._journal.unlink(missing_ok=True)
        self.base = read_motion(base_path)
        if self.base.joint_names != tuple(robot.joint_names):
            raise InputFormatError(
                base_path, None, f"clip {name!r} is for robot {self.base.robot!r}, not {robot.name!r}"
            )
        self.motion = self.base
        self._replay()
        self.library.save_motion(name, self.motion)

    # ------------------------------------------------------------------------------------------- the journal

    def _replay(self) -> None:
        if not self._journal.is_file():
            return
        raw = self._journal.read_bytes()
        lines = raw.split(b"\n")
        good = 0  # bytes of the journal that parsed
        for i, line in enumerate(lines, 1):
            if not line.strip():
                good += len(line) + 1
                continue
            try:
                entry = json.loads(line)
                if not isinstance(entry, dict) or entry.get("v") != JOURNAL_VERSION:
                    raise ValueError("not a journal entry of version 1")
                self._do(entry, journal=False)
            except (ValueError, KeyError, TypeError, ops.EditError, LibraryError, InputFormatError) as exc:
                last = all(not rest.strip() for rest in lines[i:])
                if last:  # a torn tail (a crash while writing it): cut it so the next entry starts on a fresh line
                    self.problems.append(f"{self._journal}:{i}: {exc} (torn last line dropped)")
                    with self._journal.open("r+b") as fh:
                        fh.truncate(good)
                        os.fsync(fh.fileno())
                    return
                # a fault before the end: the clip stays as replayed up to it, and the journal is set aside
                # (kept for a look) so what is done from now on replays
                broken = self.library.clip_file(self.name, "journal.broken.jsonl")
                os.replace(self._journal, broken)
                self.motion.save(self.library.clip_file(self.name, "base.npz"))
                self.base = self.motion
                self._undo.clear()
                self._redo.clear()
                self._ops.clear()
                self._undone_ops.clear()
                self.problems.append(
                    f"{self._journal}:{i}: {exc} (replayed up to there; the journal is kept as {broken.name})"
                )
                return
            good += len(line) + 1

    def _append(self, entry: dict[str, Any]) -> None:
        entry = {"v": JOURNAL_VERSION, **entry, "ts": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
        data = (json.dumps(entry, separators=(",", ":")) + "\n").encode()
        fd = os.open(self._journal, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            os.write(fd, data)
            os.fsync(fd)
        finally:
            os.close(fd)

    # ---------------------------------------------------------------------------------------------- edits

    def _asset(self, m: Motion) -> str:
        """Store ``m`` under the clip's ``assets/`` by content; returns the asset id."""
        h = hashlib.sha256(motion_bytes(m)).hexdigest()[:32]
        path = self.library.clip_file(self.name, f"assets/{h}.npz")
        if not path.is_file():
            path.parent.mkdir(exist_ok=True)
            m.save(path)
        return h

    def _load_asset(self, h: str) -> Motion:
        path = self.library.clip_file(self.name, f"assets/{h}.npz")
        return read_motion(path)

    def _run(self, op: str, p: dict[str, Any]) -> Change:
        m, r = self.motion, self.robot
        if op == "trim":
            return Change(ops.trim(m, p["start"], p.get("end")))
        if op == "delete_range":
            return Change(ops.delete_range(m, p["start"], p["end"], p.get("blend_s", 0.0)))
        if op == "split_keep":
            a, b = ops.split(m, p["t"])
            return Change(a if p.get("part", "first") == "first" else b)
        if op == "speed":
            res = ops.speed(m, p["x"], r)
            return Change(res.motion, res.notes)
        if op == "mirror":
            return Change(ops.mirror(m, r, p.get("groups")))
        if op == "concat":
            other = self._load_asset(p["asset"])
            return Change(ops.concat(m, other, p.get("blend_s", 0.0)))
        if op == "keyframe":
            pose = {str(k): float(v) for k, v in dict(p["pose"]).items()}
            w = float(p.get("window_s", 0.5))
            windows = ops.keyframe_windows(m, p["t"], pose, r, w, p.get("groups"))
            wide = [f"{j} {x:.2f} s" for j, x in windows.items() if x > w + 1e-9]
            notes = (f"keyframe: window widened to keep the velocity limits ({', '.join(wide)})",) if wide else ()
            return Change(ops.keyframe(m, p["t"], pose, r, w, p.get("groups")), notes)
        if op == "replace":
            other = self._load_asset(p["asset"])
            if other.joint_names != m.joint_names:
                raise ops.EditError("replace: the motion holds other joints")
            return Change(other)
        raise ops.EditError(f"unknown edit {op!r}")

    def _do(self, entry: dict[str, Any], journal: bool) -> Change:
        kind = entry["kind"]
        if kind == "undo":
            if not self._undo:
                raise ops.EditError("nothing to undo")
            self._redo.append(self.motion)
            self.motion = self._undo.pop()
            if self._ops:
                self._undone_ops.append(self._ops.pop())
            change = Change(self.motion)
        elif kind == "redo":
            if not self._redo:
                raise ops.EditError("nothing to redo")
            self._undo.append(self.motion)
            self.motion = self._redo.pop()
            if self._undone_ops:
                self._ops.append(self._undone_ops.pop())
            change = Change(self.motion)
        elif kind == "op":
            op, params = str(entry["op"]), dict(entry.get("params", {}))
            change = self._run(op, params)
            self._undo.append(self.motion)
            self._redo.clear()
            self._undone_ops.clear()
            self.motion = change.motion
            self._ops.append((op, params))
        else:
            raise ValueError(f"unknown journal entry kind {kind!r}")
        if journal:
            self._append(entry)
            self.library.save_motion(self.name, self.motion)
        return change

    def apply(self, op: str, **params: Any) -> Change:
        """Run edit ``op`` with ``params`` on the current motion (see the module docstring); journalled.

        ``concat`` takes ``clip=NAME`` (another clip of the library) or ``motion=Motion``; ``replace`` takes
        ``motion=Motion``; the motion is stored in the clip's assets so the journal replays the same."""
        params = dict(params)
        if op in ("concat", "replace"):
            other = params.pop("motion", None)
            clip = params.pop("clip", None)
            if other is None and clip is not None:
                other = self.library.load_motion(str(clip), self.robot)
            if other is None and "asset" not in params:
                raise ops.EditError(f"{op}: give clip=NAME or motion=Motion")
            if other is not None:
                params["asset"] = self._asset(other)
        # JSON values only (numpy numbers and arrays as plain ones): what replays is what ran
        params = json.loads(json.dumps(params, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o)))
        return self._do({"kind": "op", "op": op, "params": params}, journal=True)

    def undo(self) -> Motion:
        """Step back one edit (:class:`EditError` when there is none); journalled."""
        return self._do({"kind": "undo"}, journal=True).motion

    def redo(self) -> Motion:
        """Step forward one undone edit; journalled."""
        return self._do({"kind": "redo"}, journal=True).motion

    @property
    def history(self) -> list[tuple[str, dict[str, Any]]]:
        """The edits (op, parameters) that lead from the base to the current motion, oldest first."""
        return list(self._ops)

    @property
    def can_undo(self) -> bool:
        return bool(self._undo)

    @property
    def can_redo(self) -> bool:
        return bool(self._redo)

    def flatten(self) -> None:
        """Make the current motion the base and empty the journal (the undo history is dropped)."""
        self.motion.save(self.library.clip_file(self.name, "base.npz"))
        self._journal.unlink(missing_ok=True)
        self.base = self.motion
        self._undo.clear()
        self._redo.clear()
        self._ops.clear()
        self._undone_ops.clear()
