"""Edits of a :class:`~kinemimic.motion.Motion`: pure functions returning a new motion (the input is untouched).

Times are seconds from the motion's first frame; every result starts at 0. Angles are radians. A motion is
taken to be sampled at its ``fps`` (the recorder and the pipeline write it so); results keep that rate.

Joining: :func:`concat` puts the first frame of ``b`` one frame interval after the last of ``a``, so
``len(concat(a, b)) == len(a) + len(b)`` and the playing time (frames / fps) is the sum;
``concat(*split(m, t), blend_s=0)`` is ``m`` again.

Joint groups (:func:`joint_groups`) come from the profile's roles: ``left_arm``, ``right_arm``, ``left_leg``,
``right_leg``, ``trunk``, ``head``, and the unions ``arms``, ``legs``, ``all``. A value edit (:func:`mirror`,
:func:`keyframe`) given ``groups`` changes only the joints of those groups.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from kinemimic.errors import ConfigError
from kinemimic.motion import Motion

FloatArray = NDArray[np.float64]

#: How far :func:`keyframe` may widen its window (times the window asked for) to keep the velocity limits.
WIDEN_MAX = 4.0

#: Tolerance (s) of time comparisons: a frame at ``t`` within it counts as at ``t``.
EPS_S = 1e-9

_GROUP_ROLES: dict[str, tuple[str, ...]] = {
    "left_arm": ("l_shoulder_pitch", "l_shoulder_roll", "l_elbow"),
    "right_arm": ("r_shoulder_pitch", "r_shoulder_roll", "r_elbow"),
    "left_leg": ("l_hip_yaw", "l_hip_roll", "l_hip_pitch", "l_knee", "l_ankle_pitch", "l_ankle_roll", "l_toe"),
    "right_leg": ("r_hip_yaw", "r_hip_roll", "r_hip_pitch", "r_knee", "r_ankle_pitch", "r_ankle_roll", "r_toe"),
    "trunk": ("trunk_roll",),
    "head": ("neck_pan", "neck_tilt"),
}
_UNIONS: dict[str, tuple[str, ...]] = {
    "arms": ("left_arm", "right_arm"),
    "legs": ("left_leg", "right_leg"),
    "all": tuple(_GROUP_ROLES),
}
#: The group names :func:`group_mask` accepts, the six chains first.
GROUP_NAMES: tuple[str, ...] = (*_GROUP_ROLES, *_UNIONS)


class EditError(ConfigError):
    """An edit that cannot be made as asked (a time outside the motion, joints that do not match, ...)."""


# ---------------------------------------------------------------------------------------------------- groups


def joint_groups(robot: Any) -> dict[str, tuple[str, ...]]:
    """The six chains of ``robot`` (a :class:`~kinemimic.robot.RobotModel`) as joint names in command order:
    ``{"left_arm": (...), "right_arm": ..., "left_leg": ..., "right_leg": ..., "trunk": ..., "head": ...}``
    (a chain the robot lacks is an empty tuple)."""
    out: dict[str, tuple[str, ...]] = {}
    for g, roles in _GROUP_ROLES.items():
        idx = sorted(robot.roles[r] for r in roles if r in robot.roles)
        out[g] = tuple(robot.joint_names[i] for i in idx)
    return out


def group_mask(robot: Any, groups: Iterable[str] | None) -> NDArray[np.bool_]:
    """Boolean mask (n,) over ``robot``'s joints: True for the joints of ``groups`` (names of
    :data:`GROUP_NAMES`); ``None`` means every joint."""
    n = len(robot.joint_names)
    if groups is None:
        return np.ones(n, dtype=bool)
    chains = joint_groups(robot)
    index = {name: i for i, name in enumerate(robot.joint_names)}
    mask = np.zeros(n, dtype=bool)
    for g in groups:
        if g in _UNIONS:
            parts: tuple[str, ...] = _UNIONS[g]
        elif g in chains:
            parts = (g,)
        else:
            raise EditError(f"joint group {g!r}: groups are {', '.join(GROUP_NAMES)}")
        for p in parts:
            for name in chains[p]:
                mask[index[name]] = True
    return mask


# ---------------------------------------------------------------------------------------------------- helpers


def _rel(m: Motion) -> FloatArray:
    return m.t - m.t[0] if len(m) else m.t


def _dt(m: Motion) -> float:
    if m.fps > 0:
        return 1.0 / m.fps
    if len(m) > 1:
        return float(np.median(np.diff(m.t)))
    raise EditError("the motion has no frame rate")


def _select(m: Motion, keep: NDArray[np.bool_]) -> Motion:
    t = m.t[keep]
    if len(t) == 0:
        raise EditError("the edit leaves no frame")
    return Motion(
        t=t - t[0],
        q=m.q[keep],
        joint_names=m.joint_names,
        fps=m.fps,
        robot=m.robot,
        mode=m.mode,
        stability=m.stability[keep],
        com=m.com[keep],
        source=m.source,
        meta=dict(m.meta),
    )


def _replace(m: Motion, **kw: Any) -> Motion:
    fields: dict[str, Any] = dict(
        t=m.t, q=m.q, joint_names=m.joint_names, fps=m.fps, robot=m.robot, mode=m.mode,
        stability=m.stability, com=m.com, source=m.source, meta=dict(m.meta),
    )  # fmt: skip
    fields.update(kw)
    return Motion(**fields)


def _check_time(m: Motion, name: str, t: float) -> float:
    t = float(t)
    if not np.isfinite(t) or t < -EPS_S or t > m.duration_s + EPS_S:
        raise EditError(f"{name} {t:g} s is outside the motion (0 to {m.duration_s:.3f} s)")
    return t


def _check_robot(m: Motion, robot: Any) -> None:
    if tuple(robot.joint_names) != m.joint_names:
        raise EditError(f"the motion holds joints of {m.robot!r}, not of {robot.name!r}")


# ------------------------------------------------------------------------------------------------- time edits


def trim(m: Motion, start: float = 0.0, end: float | None = None) -> Motion:
    """The frames from ``start`` to ``end`` s (both kept; ``end`` None: to the end), re-timed to start at 0."""
    end = m.duration_s if end is None else end
    start = _check_time(m, "start", start)
    end = _check_time(m, "end", end)
    if end < start:
        raise EditError(f"trim {start:g}:{end:g}: the end comes before the start")
    rel = _rel(m)
    return _select(m, (rel >= start - EPS_S) & (rel <= end + EPS_S))


def split(m: Motion, t: float) -> tuple[Motion, Motion]:
    """Two motions: the frames before ``t`` s and the frames from ``t`` on (each re-timed to start at 0);
    ``concat(a, b, 0)`` gives ``m`` back. Both parts must hold a frame."""
    t = _check_time(m, "split time", t)
    rel = _rel(m)
    before = rel < t - EPS_S
    if not before.any() or before.all():
        raise EditError(f"split at {t:g} s leaves one part empty (the motion runs 0 to {m.duration_s:.3f} s)")
    return _select(m, before), _select(m, ~before)


def delete_range(m: Motion, start: float, end: float, blend_s: float = 0.0) -> Motion:
    """``m`` without its frames from ``start`` to ``end`` s (both removed); what follows is joined to what
    precedes as :func:`concat` joins, with a blend of ``blend_s`` s (0: a plain cut)."""
    start = _check_time(m, "start", start)
    end = _check_time(m, "end", end)
    if end < start:
        raise EditError(f"delete {start:g}:{end:g}: the end comes before the start")
    rel = _rel(m)
    a = rel < start - EPS_S
    b = rel > end + EPS_S
    if not a.any() and not b.any():
        raise EditError(f"delete {start:g}:{end:g} removes every frame")
    if not a.any():
        return _select(m, b)
    if not b.any():
        return _select(m, a)
    return concat(_select(m, a), _select(m, b), blend_s)


@dataclass(frozen=True)
class Retimed:
    """The result of :func:`speed`: the ``motion``, the ``requested`` factor, and ``stretched``: the intervals
    (start, end) s of the result where a joint's velocity limit made it play slower than requested."""

    motion: Motion
    requested: float
    stretched: tuple[tuple[float, float], ...] = ()

    @property
    def notes(self) -> tuple[str, ...]:
        if not self.stretched:
            return ()
        total = sum(b - a for a, b in self.stretched)
        return (
            f"speed {self.requested:g}: slowed in {len(self.stretched)} place(s) ({total:.2f} s in all) to keep "
            "every joint within its velocity limit",
        )


def speed(m: Motion, x: float, robot: Any) -> Retimed:
    """``m`` played ``x`` times as fast (``x = 0.5``: half speed, twice as long), resampled at its fps.

    Re-timed so that no joint moves faster than its velocity limit (``robot.max_velocity_rad_s``) between any
    two frames: where ``x`` would exceed one, that stretch plays slower (given in :attr:`Retimed.stretched`).
    """
    _check_robot(m, robot)
    x = float(x)
    if not (np.isfinite(x) and x > 0):
        raise EditError(f"speed {x:g}: must be a positive number")
    dt = _dt(m)
    if len(m) < 2:
        return Retimed(m, x)
    s = _rel(m)
    ds = np.diff(s)
    dq = np.abs(np.diff(m.q, axis=0))  # (T-1, n)
    vmax = np.asarray(robot.max_velocity_rad_s, dtype=np.float64)
    # the greatest rate (source s per output s) each interval allows: |dq/ds| * rate <= vmax
    with np.errstate(divide="ignore", invalid="ignore"):
        allowed = np.min(np.where(dq > 0, vmax[None, :] * ds[:, None] / dq, np.inf), axis=1)
    rate = np.minimum(x, allowed * (1 - 1e-9))
    slow = rate < x * (1 - 1e-9)
    out_dt = ds / rate
    tau = np.concatenate([[0.0], np.cumsum(out_dt)])  # output time of each source frame
    # uniform frames at fps; the last one lands on the end (the curve is stretched by < 1 frame, never sped up)
    n_frames = max(1, int(np.ceil(tau[-1] / dt - 1e-6)))
    scale = n_frames * dt / tau[-1]
    tau = tau * scale
    t_new = np.arange(n_frames + 1) * dt
    src = np.interp(t_new, tau, s)
    q = np.stack([np.interp(src, s, m.q[:, j]) for j in range(m.q.shape[1])], axis=1)
    com = np.stack([np.interp(src, s, m.com[:, k]) for k in range(3)], axis=1)
    idx = np.clip(np.searchsorted(s, src + EPS_S, side="right") - 1, 0, len(m) - 1)
    stretched: list[tuple[float, float]] = []
    for i in np.flatnonzero(slow):
        a, b = float(tau[i]), float(tau[i + 1])
        if stretched and abs(stretched[-1][1] - a) < 1e-9:
            stretched[-1] = (stretched[-1][0], b)
        else:
            stretched.append((a, b))
    out = _replace(m, t=t_new, q=q, com=com, stability=m.stability[idx])
    return Retimed(out, x, tuple((round(a, 6), round(b, 6)) for a, b in stretched))


def resample(m: Motion, fps: float) -> Motion:
    """``m`` at ``fps`` frames a second (linear interpolation; the last frame lands on or just before the end)."""
    fps = float(fps)
    if not (np.isfinite(fps) and fps > 0):
        raise EditError(f"frame rate {fps:g}: must be > 0")
    s = _rel(m)
    t_new = np.arange(int(np.floor(m.duration_s * fps + 1e-6)) + 1) / fps
    q = np.stack([np.interp(t_new, s, m.q[:, j]) for j in range(m.q.shape[1])], axis=1)
    com = np.stack([np.interp(t_new, s, m.com[:, k]) for k in range(3)], axis=1)
    idx = np.clip(np.searchsorted(s, t_new + EPS_S, side="right") - 1, 0, len(m) - 1)
    return _replace(m, t=t_new, q=q, com=com, stability=m.stability[idx], fps=fps)


def concat(a: Motion, b: Motion, blend_s: float = 0.0) -> Motion:
    """``a`` then ``b`` (same joints), ``b``'s first frame one frame interval after ``a``'s last, and ``b``'s
    frames before ``blend_s`` s replaced by a cubic (Hermite) transition from ``a``'s last pose and velocity
    to ``b``'s pose and velocity at ``blend_s``: continuous in position and velocity. The result has
    ``len(a) + len(b)`` frames (``b`` is first :func:`resample`d to ``a``'s fps when its rate differs)."""
    if a.joint_names != b.joint_names:
        raise EditError(f"cannot join a motion of {b.robot!r} joints to one of {a.robot!r}")
    blend_s = float(blend_s)
    if not (np.isfinite(blend_s) and blend_s >= 0):
        raise EditError(f"blend {blend_s:g} s: must be >= 0")
    if blend_s > b.duration_s + EPS_S:
        raise EditError(f"blend {blend_s:g} s is longer than the motion joined ({b.duration_s:.3f} s)")
    if a.fps > 0 and b.fps > 0 and abs(a.fps - b.fps) > 1e-9:
        b = resample(b, a.fps)
    dt = _dt(a)
    ta = _rel(a)
    tb = _rel(b) + ta[-1] + dt
    qb = np.array(b.q, dtype=np.float64)
    if blend_s > EPS_S:
        rb = _rel(b)
        h = dt + blend_s  # from a's last frame to b's frame at blend_s
        p0 = a.q[-1]
        v0 = (a.q[-1] - a.q[-2]) / (ta[-1] - ta[-2]) if len(a) > 1 else np.zeros_like(p0)
        p1 = b.sample(b.t[0] + blend_s)
        e = min(dt, max(blend_s, 1e-6)) / 2
        lo, hi = max(0.0, blend_s - e), min(b.duration_s, blend_s + e)
        v1 = (b.sample(b.t[0] + hi) - b.sample(b.t[0] + lo)) / (hi - lo) if hi > lo else np.zeros_like(p0)
        sel = rb < blend_s - EPS_S
        u = ((rb[sel] + dt) / h)[:, None]
        h00 = 2 * u**3 - 3 * u**2 + 1
        h10 = u**3 - 2 * u**2 + u
        h01 = -2 * u**3 + 3 * u**2
        h11 = u**3 - u**2
        qb[sel] = h00 * p0 + h10 * h * v0 + h01 * p1 + h11 * h * v1
    return _replace(
        a,
        t=np.concatenate([ta, tb]),
        q=np.concatenate([a.q, qb]),
        stability=np.concatenate([a.stability, b.stability]),
        com=np.concatenate([a.com, b.com]),
    )


# ------------------------------------------------------------------------------------------------ value edits


def mirror(m: Motion, robot: Any, groups: Iterable[str] | None = None) -> Motion:
    """Left and right swapped with the robot's mirror map and signs (the face-to-face mirror,
    :meth:`RobotModel.mirror`), the COM reflected in y. With ``groups`` only those joints take their mirrored
    value; the motion's mode flips only when every joint is mirrored. ``mirror(mirror(m))`` is ``m``."""
    _check_robot(m, robot)
    mask = group_mask(robot, groups)
    mq = robot.mirror(np.asarray(m.q))
    q = np.where(mask[None, :], mq, m.q)
    if mask.all():
        return _replace(m, q=q, com=m.com * np.array([1.0, -1.0, 1.0]), mode="mirror" if m.mode == "show" else "show")
    return _replace(m, q=q)


def _bump(u: FloatArray) -> FloatArray:
    """1 at 0, 0 from |u| >= 1, smooth (C1) between: the keyframe's weight over its window."""
    return np.where(np.abs(u) < 1, 0.5 + 0.5 * np.cos(np.pi * np.clip(u, -1, 1)), 0.0)


def keyframe(
    m: Motion,
    t: float,
    pose: Mapping[str, float],
    robot: Any = None,
    window_s: float = 0.5,
    groups: Iterable[str] | None = None,
) -> Motion:
    """``m`` with the joints of ``pose`` ({joint name: rad}) at exactly those angles at ``t`` s, the change
    blended in and out smoothly over ``window_s`` s on each side (a raised cosine: the pose is held, velocity
    0 relative to the motion, at ``t``). A frame is inserted at ``t`` when the motion has none there.

    With ``robot``: angles outside a joint's limits and joints outside ``groups`` are refused, a joint's
    window is widened (up to :data:`WIDEN_MAX` times) where the blend would move it faster than its velocity
    limit or than the motion already does there (:func:`keyframe_windows` gives the windows used; what is
    still too fast shows in :func:`velocity_limit_hits`), and the result is kept within the position limits."""
    return _keyframe(m, t, pose, robot, window_s, groups)[0]


def keyframe_windows(
    m: Motion,
    t: float,
    pose: Mapping[str, float],
    robot: Any,
    window_s: float = 0.5,
    groups: Iterable[str] | None = None,
) -> dict[str, float]:
    """The blend window (s, each side) :func:`keyframe` uses for each joint of ``pose``."""
    return _keyframe(m, t, pose, robot, window_s, groups)[1]


def _keyframe(
    m: Motion,
    t: float,
    pose: Mapping[str, float],
    robot: Any,
    window_s: float,
    groups: Iterable[str] | None,
) -> tuple[Motion, dict[str, float]]:
    t = _check_time(m, "keyframe time", t)
    window_s = float(window_s)
    if not (np.isfinite(window_s) and window_s > 0):
        raise EditError(f"keyframe window {window_s:g} s: must be > 0")
    index = {n: i for i, n in enumerate(m.joint_names)}
    mask = None
    if robot is not None:
        _check_robot(m, robot)
        mask = group_mask(robot, groups)
    elif groups is not None:
        raise EditError("keyframe: joint groups need the robot")
    targets: dict[int, float] = {}
    for name, val in pose.items():
        if name not in index:
            raise EditError(f"keyframe: no joint {name!r} (joints: {', '.join(m.joint_names)})")
        j = index[name]
        v = float(val)
        if not np.isfinite(v):
            raise EditError(f"keyframe: {name} = {v}: not a number")
        if robot is not None:
            lo, hi = float(robot.lower_rad[j]), float(robot.upper_rad[j])
            if v < lo - 1e-9 or v > hi + 1e-9:
                raise EditError(
                    f"keyframe: {name} = {np.rad2deg(v):.1f} deg is outside its limits "
                    f"[{np.rad2deg(lo):.1f}, {np.rad2deg(hi):.1f}] deg"
                )
            if mask is not None and not mask[j]:
                raise EditError(f"keyframe: joint {name!r} is in a joint group switched off")
        targets[j] = v
    rel = _rel(m)
    at = np.flatnonzero(np.abs(rel - t) <= EPS_S)
    if len(at):
        base = m
        k = int(at[0])
    else:
        k = int(np.searchsorted(rel, t))
        w = (t - rel[k - 1]) / (rel[k] - rel[k - 1])
        row = m.sample(m.t[0] + t)
        com = (1 - w) * m.com[k - 1] + w * m.com[k]
        base = _replace(
            m,
            t=np.insert(rel, k, t),
            q=np.insert(m.q, k, row, axis=0),
            stability=np.insert(m.stability, k, m.stability[k - 1]),
            com=np.insert(m.com, k, com, axis=0),
        )
    q = np.array(base.q, dtype=np.float64)
    s = _rel(base)
    ds = np.diff(s)
    widest = min(WIDEN_MAX * window_s, max(s[k], s[-1] - s[k], window_s))
    windows: dict[str, float] = {}
    for j, v in targets.items():
        d = v - q[k, j]
        w_j = window_s
        v_orig = np.abs(np.diff(q[:, j])) / ds if len(s) > 1 else np.zeros(0)
        while True:
            col = q[:, j] + d * _bump((s - s[k]) / w_j)
            if robot is None or len(s) < 2 or w_j >= widest:
                break
            allowed = np.maximum(float(robot.max_velocity_rad_s[j]), v_orig) * (1 + 1e-9)
            if np.all(np.abs(np.diff(col)) / ds <= allowed):
                break
            w_j = min(w_j * 1.25, widest)
        col[k] = v  # exactly, not up to rounding
        q[:, j] = col
        windows[m.joint_names[j]] = round(w_j, 4)
    if robot is not None:
        q = np.clip(q, robot.lower_rad, robot.upper_rad)
    return _replace(base, t=s, q=q), windows


# --------------------------------------------------------------------------------------------------- the limits


@dataclass(frozen=True)
class LimitHit:
    """A stretch where a joint meets a limit: ``kind`` ``"lower"``/``"upper"`` (position) or ``"velocity"``;
    ``start_s``/``end_s`` from the first frame; ``frames`` how many frames; ``worst`` the largest value met
    (rad, or rad/s for velocity, as a magnitude)."""

    joint: str
    kind: str
    start_s: float
    end_s: float
    frames: int
    worst: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {
            "joint": self.joint,
            "kind": self.kind,
            "start_s": round(self.start_s, 4),
            "end_s": round(self.end_s, 4),
            "frames": self.frames,
            "worst": round(self.worst, 5),
        }


def _runs(flags: NDArray[np.bool_]) -> list[tuple[int, int]]:
    """(first, last) index of each run of True."""
    if not flags.any():
        return []
    d = np.diff(np.concatenate([[0], flags.astype(np.int8), [0]]))
    starts = np.flatnonzero(d == 1)
    ends = np.flatnonzero(d == -1) - 1
    return list(zip(starts.tolist(), ends.tolist(), strict=True))


def limit_hits(m: Motion, robot: Any, tol_rad: float = np.deg2rad(0.5)) -> list[LimitHit]:
    """Where a joint sits at (within ``tol_rad``) or beyond its position limit, one :class:`LimitHit` per
    stretch, in time order. A limit the robot's standing pose itself rests on (a straight knee) is not
    counted: standing there is the design, not a clamp."""
    _check_robot(m, robot)
    rel = _rel(m)
    out: list[LimitHit] = []
    stand = np.asarray(robot.standing_q, dtype=np.float64)
    for j, name in enumerate(m.joint_names):
        lo, hi = float(robot.lower_rad[j]), float(robot.upper_rad[j])
        for kind, flags, val in (
            ("lower", m.q[:, j] <= lo + tol_rad, lo),
            ("upper", m.q[:, j] >= hi - tol_rad, hi),
        ):
            if abs(stand[j] - val) <= tol_rad:
                continue
            for a, b in _runs(flags):
                out.append(LimitHit(name, kind, float(rel[a]), float(rel[b]), b - a + 1, abs(val)))
    return sorted(out, key=lambda h: (h.start_s, h.joint))


def joint_velocity(m: Motion) -> FloatArray:
    """Joint velocities (T-1, n) rad/s between consecutive frames."""
    if len(m) < 2:
        return np.zeros((0, len(m.joint_names)))
    return np.diff(m.q, axis=0) / np.diff(m.t)[:, None]


def velocity_limit_hits(m: Motion, robot: Any, tol: float = 1e-6) -> list[LimitHit]:
    """Where a joint moves faster than its velocity limit between two frames (beyond a relative ``tol``);
    a hit's times are of the interval's first and last frames."""
    _check_robot(m, robot)
    rel = _rel(m)
    v = np.abs(joint_velocity(m))
    vmax = np.asarray(robot.max_velocity_rad_s, dtype=np.float64)
    out: list[LimitHit] = []
    for j, name in enumerate(m.joint_names):
        for a, b in _runs(v[:, j] > vmax[j] * (1 + tol)):
            out.append(
                LimitHit(name, "velocity", float(rel[a]), float(rel[b + 1]), b - a + 1, float(v[a : b + 1, j].max()))
            )
    return sorted(out, key=lambda h: (h.start_s, h.joint))
