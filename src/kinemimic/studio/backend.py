"""The studio's calls into :mod:`kinemimic.editing` (library, edit session with its journal, edits, programs,
checks), in the shape the page needs: edit parameters from widgets (degrees, seconds) to the editing module's
(radians, seconds), check results as timeline marks ``{"kind", "t", "t_end", "detail"}``.
"""

from __future__ import annotations

import importlib
import re
from pathlib import Path
from typing import Any

import numpy as np

from kinemimic.errors import ConfigError, InputFormatError
from kinemimic.motion import Motion
from kinemimic.robot import RobotModel
from kinemimic.skeleton import SkeletonSequence


def _editing(name: str) -> Any:
    return importlib.import_module(f"kinemimic.editing.{name}")


def open_library(root: str | Path) -> Any:
    """The :class:`~kinemimic.editing.library.ClipLibrary` at ``root`` (created when missing)."""
    return _editing("library").ClipLibrary(root)


def chains(robot: RobotModel) -> dict[str, tuple[str, ...]]:
    """The robot's joint chains (``left_arm`` … ``head``) as joint names."""
    return dict(_editing("ops").joint_groups(robot))


def chain_names(robot: RobotModel) -> list[str]:
    return [g for g, names in chains(robot).items() if names]


def unique_name(library: Any, wanted: str) -> str:
    """A valid clip name from ``wanted`` (characters outside ``[A-Za-z0-9_.-]`` become ``-``) that no clip has."""
    base = re.sub(r"[^A-Za-z0-9_.-]+", "-", wanted).strip("-.")[:56] or "clip"
    base = re.sub(r"\.\.+", ".", base)
    if not base[0].isalnum():
        base = "c" + base
    name, k = base, 2
    while library.clip_dir(name).exists():
        name = f"{base}-{k}"
        k += 1
    return name


class Editor:
    """An :class:`~kinemimic.editing.session.EditSession` on one clip plus the skeleton it came from."""

    def __init__(self, library: Any, name: str, robot: RobotModel) -> None:
        self.session = _editing("session").EditSession(library, name, robot)
        self.name = name
        try:
            self.skeleton: SkeletonSequence | None = library.load_skeleton(name)
        except (InputFormatError, ConfigError, OSError, ValueError):
            self.skeleton = None

    @property
    def motion(self) -> Motion:
        return self.session.motion

    @property
    def problems(self) -> list[str]:
        return list(self.session.problems)

    def undo(self) -> bool:
        if not self.session.can_undo:
            return False
        self.session.undo()
        return True

    def redo(self) -> bool:
        if not self.session.can_redo:
            return False
        self.session.redo()
        return True


def open_editor(library: Any, name: str, robot: RobotModel) -> Editor:
    return Editor(library, name, robot)


def apply(editor: Editor, op: str, robot: RobotModel, **p: Any) -> list[str]:
    """Apply a page edit to ``editor``'s clip (journalled); the notes the edit gave. Ops: ``trim`` /
    ``delete_range`` (start, end s), ``speed`` (factor), ``mirror`` (groups), ``join`` (other Motion,
    other_name, blend_s), ``keyframe`` (t s, pose_deg {joint: deg}, window_s, groups), ``stand``."""
    s = editor.session
    if op == "trim":
        change = s.apply("trim", start=float(p["start"]), end=float(p["end"]))
    elif op == "delete_range":
        change = s.apply("delete_range", start=float(p["start"]), end=float(p["end"]), blend_s=0.2)
    elif op == "speed":
        change = s.apply("speed", x=float(p["factor"]))
    elif op == "mirror":
        change = s.apply("mirror", groups=p.get("groups"))
    elif op == "join":
        change = s.apply("concat", clip=p["other_name"], blend_s=float(p.get("blend_s", 0.0)))
    elif op == "keyframe":
        groups = p.get("groups")
        allowed = None
        if groups is not None:
            mask = _editing("ops").group_mask(robot, groups)
            allowed = {n for n, k in zip(robot.joint_names, mask, strict=True) if k}
        pose = {n: float(np.deg2rad(v)) for n, v in p["pose_deg"].items() if allowed is None or n in allowed}
        change = s.apply("keyframe", t=float(p["t"]), pose=pose, window_s=float(p.get("window_s", 0.5)),
                         groups=groups)  # fmt: skip
    elif op == "stand":
        stood, notes = make_it_stand(s.motion, robot)
        change = s.apply("replace", motion=stood)
        return list(notes) + list(getattr(change, "notes", ()))
    else:
        raise ConfigError(f"unknown edit {op!r}")
    return list(getattr(change, "notes", ()))


#: The chain a hand or foot target moves.
TARGET_CHAINS = {"l_hand": "left_arm", "r_hand": "right_arm", "l_sole": "left_leg", "r_sole": "right_leg"}


def reach(robot: RobotModel, q: np.ndarray, site: str, target: np.ndarray, iterations: int = 60) -> np.ndarray:
    """``q`` (n,) rad with the joints of ``site``'s chain (:data:`TARGET_CHAINS`) moved so the site (robot frame,
    m) comes as near ``target`` (3,) as the joints' limits allow: damped least squares on the model's site
    Jacobian (MuJoCo). The other joints are unchanged."""
    import mujoco

    names = set(chains(robot)[TARGET_CHAINS[site]])
    idx = np.array([i for i, n in enumerate(robot.joint_names) if n in names], np.int64)
    q = np.array(q, np.float64)
    m = robot.model
    jac = np.zeros((3, m.nv))
    sid = robot.sites[site]
    # a straight limb is singular (a hanging arm or a straight leg cannot start to shorten): start a little
    # toward the middle of the joints' ranges
    mid = 0.5 * (robot.lower_rad[idx] + robot.upper_rad[idx])
    q[idx] += 0.15 * (mid - q[idx])
    for _ in range(iterations):
        d = robot.kinematics(q)
        err = np.asarray(target, np.float64) - d.site_xpos[sid]
        if np.linalg.norm(err) < 1e-4:
            break
        mujoco.mj_comPos(m, d)  # the Jacobian needs the dofs' motion axes
        mujoco.mj_jacSite(m, d, jac, None, sid)
        J = jac[:, robot.dof_index[idx]]
        dq = J.T @ np.linalg.solve(J @ J.T + (0.02**2) * np.eye(3), err)
        q[idx] = np.clip(q[idx] + np.clip(dq, -0.3, 0.3), robot.lower_rad[idx], robot.upper_rad[idx])
    return q


def split(motion: Motion, t: float) -> tuple[Motion, Motion]:
    return _editing("ops").split(motion, float(t))


VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v")


class _EveryFrame:
    """Stands in for a video source's pose estimator and keeps every frame's time and bodies."""

    def __init__(self, estimator: Any) -> None:
        self.estimator = estimator
        self.frames: list[tuple[float, list[Any]]] = []

    def detect_video(self, rgb: Any, t: float) -> list[Any]:
        bodies = self.estimator.detect_video(rgb, t)
        self.frames.append((float(t), list(bodies)))
        return bodies

    def __getattr__(self, name: str) -> Any:
        return getattr(self.estimator, name)


def video_sequence(path: Path, model: str | None = None, timeout_s: float = 600.0) -> SkeletonSequence:
    """The skeleton of the person seen most in a video file, frame by frame (MediaPipe pose, as ``video:``;
    the model from ``model``, ``$KINEMIMIC_POSE_MODEL`` or the user cache). Frames without that person are
    not tracked."""
    import time

    from kinemimic.skeleton import N_JOINTS
    from kinemimic.sources.camera import VideoSource

    src = VideoSource(path, model=model, realtime=False)
    tap = _EveryFrame(src.estimator)
    src.estimator = tap
    src.start()
    t_end = time.monotonic() + timeout_s
    try:
        while not src.done and time.monotonic() < t_end:
            time.sleep(0.05)
    finally:
        src.close()
    counts: dict[int, int] = {}
    for _, bodies in tap.frames:
        for b in bodies:
            counts[b.body_id] = counts.get(b.body_id, 0) + 1
    if not counts:
        raise InputFormatError(path, None, "no person found in the video")
    who = max(counts, key=lambda k: counts[k])
    T = len(tap.frames)
    pos = np.zeros((T, N_JOINTS, 3))
    state = np.zeros((T, N_JOINTS), np.int8)
    for i, (_, bodies) in enumerate(tap.frames):
        for b in bodies:
            if b.body_id == who:
                pos[i], state[i] = b.positions, b.state
    t = np.array([f[0] for f in tap.frames])
    return SkeletonSequence(t - t[0], pos, state, {"format": "video", "path": str(path), "fps": src.fps})


def read_import(path: Path, robot: RobotModel, *, mode: str = "show", label: str = "") -> tuple[Motion, Any]:
    """An imported file as (motion for ``robot``, skeleton sequence or None): a ``.npz`` motion file as it is
    (it must be ``robot``'s), anything else as a recording retargeted by the whole pipeline. Bad content is
    an :class:`InputFormatError` naming ``label``."""
    if path.suffix.lower() == ".npz":
        try:
            m = Motion.load(path)
        except InputFormatError as exc:
            raise InputFormatError(label or path, None, str(exc).split(": ", 1)[-1]) from None
        if m.joint_names != tuple(robot.joint_names):
            raise InputFormatError(label or path, None, f"a motion of robot {m.robot!r}, not {robot.name!r}")
        return m, None
    from kinemimic.pipeline import Pipeline, PipelineSettings
    from kinemimic.sources import load

    try:
        seq = video_sequence(path) if path.suffix.lower() in VIDEO_SUFFIXES else load(path)
    except InputFormatError as exc:
        raise InputFormatError(label or path, None, str(exc).split(": ", 1)[-1]) from None
    res = Pipeline(robot, PipelineSettings().with_mode(mode)).run(seq)
    return res.motion, seq


# ------------------------------------------------------------------------------------------------------ checks


def check(motion: Motion, robot: RobotModel) -> list[dict[str, Any]]:
    """Replay ``motion`` in physics (:func:`kinemimic.editing.check.check`); its marks for the timeline,
    in time order: ``{"kind", "t", "t_end", "detail"}`` (``detail`` the mark's label)."""
    report = _editing("check").check(motion, robot)
    return [{"kind": m.kind, "t": float(m.start_s), "t_end": float(m.end_s), "detail": m.label,
             "extra": m.detail} for m in report.marks]  # fmt: skip


def summarise_marks(marks: list[dict[str, Any]]) -> str:
    if not marks:
        return "✔ no fall, no self-collision, COM margin and limits fine"
    parts = []
    falls = [m for m in marks if m["kind"] == "fall"]
    if falls:
        parts.append(f"✖ falls at {falls[0]['t']:.2f} s")
    names = {"self_collision": "self-collision", "low_margin": "low COM margin",
             "position_limit": "at a position limit", "velocity_limit": "at a velocity limit"}  # fmt: skip
    for k, label in names.items():
        n = sum(1 for m in marks if m["kind"] == k)
        if n:
            parts.append(f"{n}× {label}")
    return " · ".join(parts)


def make_it_stand(motion: Motion, robot: RobotModel) -> tuple[Motion, list[str]]:
    """The balance stage over ``motion`` (:func:`kinemimic.editing.check.make_it_stand`): the motion and a
    note of what it changed."""
    res = _editing("check").make_it_stand(motion, robot)
    changed = sorted(res.changed_deg.items(), key=lambda kv: -kv[1])
    what = ", ".join(f"{j} {d:.1f}°" for j, d in changed[:6]) or "nothing"
    return res.motion, [f"make it stand: {res.frames_changed} frames changed; most: {what}"]


def save_program(library: Any, path: Path, text: str, robot: RobotModel) -> None:
    """Parse ``text`` as a program, check its clips against ``library`` and ``robot``, write it to ``path``."""
    prog = _editing("program")
    program = prog.parse_program(text, path.name)
    prog.validate(program, library, robot, path.name)
    prog.save_program(program, path)


def program_motion(library: Any, name: str, robot: RobotModel) -> Motion:
    """Program ``name`` of the library expanded into one motion."""
    prog = _editing("program")
    path = library.program_path(name)
    program = prog.load_program(path)
    motion, _notes = prog.expand(program, library, robot, path)
    return motion
