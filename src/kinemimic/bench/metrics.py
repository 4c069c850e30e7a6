"""Fidelity of an imitation: per limb segment, the angle between the human segment's direction in the human
hip frame and the robot segment's direction in the robot (pelvis) frame — sides swapped in face-to-face mode,
where the robot is the operator's mirror image.

Segments: upper arms, forearms, thighs, shanks, trunk (the shoulder line, which the trunk roll turns) and head
(shoulder centre → head; robot: neck → top of the head).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from kinemimic.retarget.human import mirror_positions
from kinemimic.robot.model import RobotModel
from kinemimic.skeleton import Joint, hip_frame

FloatArray = NDArray[np.float64]

J = Joint
#: segment name → (human from, human to) joints
HUMAN_SEGMENTS: dict[str, tuple[Joint, Joint]] = {
    "l_upper_arm": (J.SHOULDER_LEFT, J.ELBOW_LEFT),
    "r_upper_arm": (J.SHOULDER_RIGHT, J.ELBOW_RIGHT),
    "l_forearm": (J.ELBOW_LEFT, J.WRIST_LEFT),
    "r_forearm": (J.ELBOW_RIGHT, J.WRIST_RIGHT),
    "l_thigh": (J.HIP_LEFT, J.KNEE_LEFT),
    "r_thigh": (J.HIP_RIGHT, J.KNEE_RIGHT),
    "l_shank": (J.KNEE_LEFT, J.ANKLE_LEFT),
    "r_shank": (J.KNEE_RIGHT, J.ANKLE_RIGHT),
    "trunk": (J.SHOULDER_RIGHT, J.SHOULDER_LEFT),
    "head": (J.SHOULDER_CENTER, J.HEAD),
}
#: segment groups reported
GROUPS: dict[str, tuple[str, ...]] = {
    "upper_arm": ("l_upper_arm", "r_upper_arm"),
    "forearm": ("l_forearm", "r_forearm"),
    "thigh": ("l_thigh", "r_thigh"),
    "shank": ("l_shank", "r_shank"),
    "trunk": ("trunk",),
    "head": ("head",),
}


def _robot_points(robot: RobotModel) -> dict[str, tuple[tuple[str, Any], tuple[str, Any]]]:
    """segment → ((kind, id), (kind, id)) with kind 'joint' (anchor) or 'site'."""

    def jt(role: str) -> tuple[str, Any]:
        i = robot.role(role)
        return ("joint", int(robot.joint_ids[i])) if i is not None else ("none", None)

    def st(key: str) -> tuple[str, Any]:
        return ("site", robot.sites[key]) if key in robot.sites else ("none", None)

    pts = {}
    for s in ("l", "r"):
        pts[f"{s}_upper_arm"] = (jt(f"{s}_shoulder_roll"), jt(f"{s}_elbow"))
        pts[f"{s}_forearm"] = (jt(f"{s}_elbow"), st(f"{s}_hand"))
        pts[f"{s}_thigh"] = (jt(f"{s}_hip_pitch"), jt(f"{s}_knee"))
        pts[f"{s}_shank"] = (jt(f"{s}_knee"), jt(f"{s}_ankle_pitch"))
    pts["trunk"] = (jt("r_shoulder_pitch"), jt("l_shoulder_pitch"))
    pts["head"] = (jt("neck_pan"), st("head_top"))
    return pts


def robot_segments(robot: RobotModel, Q: FloatArray) -> dict[str, FloatArray]:
    """Unit directions (T, 3) of each robot segment in the robot frame, for joint angles ``Q`` (T, n)."""
    pts = _robot_points(robot)
    pts = {k: v for k, v in pts.items() if v[0][0] != "none" and v[1][0] != "none"}
    T = Q.shape[0]
    out = {k: np.empty((T, 3)) for k in pts}
    m, d = robot.model, mujoco.MjData(robot.model)
    base = robot.qpos(robot.standing_q)
    for i in range(T):
        d.qpos[:] = base
        d.qpos[robot.qpos_index] = Q[i]
        mujoco.mj_kinematics(m, d)
        for k, (a, b) in pts.items():
            pa = d.xanchor[a[1]] if a[0] == "joint" else d.site_xpos[a[1]]
            pb = d.xanchor[b[1]] if b[0] == "joint" else d.site_xpos[b[1]]
            out[k][i] = pb - pa
    return {k: v / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-12) for k, v in out.items()}


def human_segments(p_cam: FloatArray, mode: str = "show") -> dict[str, FloatArray]:
    """Unit directions (T, 3) of each human segment in the hip frame (mirror image in face-to-face mode)."""
    p = mirror_positions(p_cam) if mode == "mirror" else np.asarray(p_cam)
    R = hip_frame(p)
    out = {}
    for k, (a, b) in HUMAN_SEGMENTS.items():
        v = np.einsum("tji,tj->ti", R, p[:, b] - p[:, a])
        out[k] = v / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-12)
    return out


@dataclass(frozen=True)
class Fidelity:
    """Per-frame segment errors (deg) and their summary."""

    errors_deg: dict[str, FloatArray]

    def summary(self) -> dict[str, Any]:
        allv = np.concatenate(list(self.errors_deg.values()))
        per = {}
        for g, segs in GROUPS.items():
            vals = [self.errors_deg[s] for s in segs if s in self.errors_deg]
            if vals:
                v = np.concatenate(vals)
                per[g] = {"mean": round(float(v.mean()), 2), "p95": round(float(np.percentile(v, 95)), 2)}
        return {
            "mean": round(float(allv.mean()), 2),
            "p95": round(float(np.percentile(allv, 95)), 2),
            "per_segment": per,
        }


def fidelity(
    robot: RobotModel,
    p_cam: FloatArray,
    Q: FloatArray,
    mode: str = "show",
    mask: NDArray[np.bool_] | None = None,
) -> Fidelity:
    """Fidelity of joint angles ``Q`` (T, n) against skeleton positions ``p_cam`` (T, 20, 3)."""
    if mask is not None:
        p_cam, Q = p_cam[mask], Q[mask]
    h = human_segments(p_cam, mode)
    r = robot_segments(robot, Q)
    err = {}
    for k, v in r.items():
        c = np.clip(np.sum(v * h[k], axis=1), -1.0, 1.0)
        err[k] = np.rad2deg(np.arccos(c))
    return Fidelity(err)


# ------------------------------------------------------------------------------------------------------------
# What the user gets: smoothness and lag of a motion.

#: joint groups by role: a joint whose role starts with one of these prefixes
JOINT_GROUPS: dict[str, tuple[str, ...]] = {
    "arms": ("l_shoulder", "r_shoulder", "l_elbow", "r_elbow", "l_wrist", "r_wrist"),
    "legs": ("l_hip", "r_hip", "l_knee", "r_knee", "l_ankle", "r_ankle", "l_toe", "r_toe"),
    "trunk": ("trunk",),
}
#: segment groups whose lag is reported
LAG_SEGMENTS: dict[str, tuple[str, ...]] = {
    "arms": ("l_upper_arm", "r_upper_arm", "l_forearm", "r_forearm"),
    "legs": ("l_thigh", "r_thigh", "l_shank", "r_shank"),
    "trunk": ("trunk",),
}


def joint_groups(robot: RobotModel) -> dict[str, NDArray[np.bool_]]:
    """Masks (n,) of the robot's arm, leg and trunk joints (by role; a group the robot lacks is all False)."""
    out = {}
    for g, prefixes in JOINT_GROUPS.items():
        m = np.zeros(robot.n, bool)
        for role, i in robot.roles.items():
            if role.startswith(prefixes):
                m[i] = True
        out[g] = m
    return out


#: a joint moving faster than this (deg/s) between two frames has jumped: two turns a second, past any servo's
#: limit and a human arm's speed outside a throw; it is what a switch of solution branch or a pass through the
#: shoulder's singular cone looks like
JUMP_DEG_S = 720.0


def jump_steps(
    q: FloatArray, t: FloatArray, mask: NDArray[np.bool_] | None = None, deg_s: float = JUMP_DEG_S
) -> NDArray[np.bool_]:
    """(T - 1, joints of ``mask``) whether each joint of ``mask`` (n,) (default all) moved faster than ``deg_s``
    from the frame before (the step wrapped to ±180°), angles (T, n) rad at times (T,) s."""
    q = np.asarray(q, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    m = np.ones(q.shape[1], bool) if mask is None else np.asarray(mask, bool)
    step = np.abs(np.angle(np.exp(1j * np.diff(q[:, m], axis=0))))  # wrapped, rad
    return np.degrees(step) > deg_s * np.diff(t)[:, None]


def jumps(q: FloatArray, t: FloatArray, mask: NDArray[np.bool_] | None = None, deg_s: float = JUMP_DEG_S) -> dict:
    """The frames where a joint of ``mask`` (n,) (default all) jumped: moved faster than ``deg_s`` from the
    frame before, angles (T, n) rad at times (T,) s. Returns ``{"frames": count, "per_joint": {index: count}}``
    (a frame counts once however many joints jump in it)."""
    q = np.asarray(q, dtype=np.float64)
    if len(q) < 2:
        return {"frames": 0, "per_joint": {}}
    m = np.ones(q.shape[1], bool) if mask is None else np.asarray(mask, bool)
    fast = jump_steps(q, t, m, deg_s)
    idx = np.nonzero(m)[0]
    per = {int(idx[j]): int(c) for j, c in enumerate(fast.sum(0)) if c}
    return {"frames": int(fast.any(1).sum()), "per_joint": per}


def divided_differences(q: FloatArray, t: FloatArray, order: int) -> FloatArray:
    """``order``! times the ``order``-th divided difference of samples q (T, ...) at times t (T,): the exact
    derivative of that order of a polynomial of that degree, at any spacing of the samples (T − order rows)."""
    d = np.asarray(q, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    shape = (-1,) + (1,) * (d.ndim - 1)
    for k in range(1, order + 1):
        d = k * (d[1:] - d[:-1]) / (t[k:] - t[:-k]).reshape(shape)
    return d


def smoothness(motions: list[tuple[FloatArray, FloatArray]], groups: dict[str, NDArray[np.bool_]]) -> dict[str, Any]:
    """Smoothness of joint trajectories ``motions``: a list of (Q (T, n) rad, t (T,) s) recordings. Per group
    (masks (n,)): the RMS joint acceleration (deg/s²) and jerk (deg/s³), from divided differences (exact for
    polynomials however the frames are spaced: a dropped frame is no spike), over every joint and frame of the
    group, pooled over recordings (never differenced across two), the largest single-frame step (deg; across a
    gap in the frames too) and the largest speed (deg/s, the step over its frame's interval); ``max_step_deg``
    over all joints."""
    out: dict[str, Any] = {}
    top = 0.0
    for g, m in groups.items():
        if not m.any():
            continue
        acc, jerk, step, speed = [], [], 0.0, 0.0
        for Q, t in motions:
            q = np.rad2deg(np.asarray(Q, dtype=np.float64)[:, m])
            if q.shape[0] >= 2:
                step = max(step, float(np.abs(np.diff(q, axis=0)).max()))
                speed = max(speed, float(np.abs(divided_differences(q, t, 1)).max()))
            if q.shape[0] >= 3:
                acc.append(divided_differences(q, t, 2).ravel())
            if q.shape[0] >= 4:
                jerk.append(divided_differences(q, t, 3).ravel())
        top = max(top, step)

        def rms(parts: list[FloatArray]) -> float | None:
            return round(float(np.sqrt(np.mean(np.concatenate(parts) ** 2))), 1) if parts else None

        out[g] = {
            "acc_rms_deg_s2": rms(acc),
            "jerk_rms_deg_s3": rms(jerk),
            "max_step_deg": round(step, 2),
            "max_speed_deg_s": round(speed, 1),
        }
    out["max_step_deg"] = round(top, 2)
    return out


def xcorr_curve(x: FloatArray, y: FloatArray, max_lag: int) -> FloatArray:
    """Cross-correlation of ``y`` against ``x`` (both (T,) or (T, c), means removed per channel, summed over
    channels) at lags −max_lag … max_lag samples: entry k + max_lag is Σ x(t)·y(t + k) over the overlap,
    divided by the overlap's length. A ``y`` that lags ``x`` by d samples peaks at k = d."""
    x = np.asarray(x, dtype=np.float64).reshape(len(x), -1)
    y = np.asarray(y, dtype=np.float64).reshape(len(y), -1)
    x = x - x.mean(axis=0)
    y = y - y.mean(axis=0)
    T = x.shape[0]
    out = np.zeros(2 * max_lag + 1)
    for k in range(-max_lag, max_lag + 1):
        if abs(k) >= T:
            continue
        a, b = (x[: T - k], y[k:]) if k >= 0 else (x[-k:], y[: T + k])
        out[k + max_lag] = float(np.sum(a * b)) / a.shape[0]
    return out


def peak_lag(curve: FloatArray, max_lag: int) -> float:
    """The lag (samples, sub-sample by a parabola through the peak and its neighbours) where ``curve`` (from
    :func:`xcorr_curve`) peaks."""
    k = int(np.argmax(curve))
    frac = 0.0
    if 0 < k < len(curve) - 1:
        a, b, c = curve[k - 1], curve[k], curve[k + 1]
        d = a - 2 * b + c
        if d < 0:
            frac = 0.5 * (a - c) / d
    return k - max_lag + frac


def delay_s(x: FloatArray, y: FloatArray, dt: float, max_lag_s: float = 1.0) -> float:
    """The delay (s) of ``y`` behind ``x`` (sampled every ``dt`` s) that best aligns them by cross-correlation,
    searched within ±``max_lag_s``; negative when ``y`` leads."""
    K = max(1, int(round(max_lag_s / dt)))
    return peak_lag(xcorr_curve(x, y, K), K) * dt


def sinusoid_delay_s(
    filt: Any, rate_hz: float, n: int, freq_hz: float = 1.0, seconds: float = 10.0
) -> tuple[FloatArray, FloatArray]:
    """The delay (s) per joint of a filter on a ``freq_hz`` sinusoid at ``rate_hz``: ``filt(Q, t)`` maps (T, n)
    angles at times (T,) to (T, n); the phase of its output against the input, fitted by least squares over the
    second half (past the start-up), divided by 2π·``freq_hz``, and the gain (output amplitude over input). For a
    linear-phase filter (a moving average) the delay is the group delay; where the gain is near 0 it means
    nothing."""
    t = np.arange(int(seconds * rate_hz)) / rate_hz
    w = 2 * np.pi * freq_hz
    amp = np.deg2rad(20.0)
    Q = np.repeat((amp * np.sin(w * t))[:, None], n, axis=1)
    Y = np.asarray(filt(Q, t))
    h = t.shape[0] // 2
    A = np.stack([np.sin(w * t[h:]), np.cos(w * t[h:])], axis=1)
    coef, *_ = np.linalg.lstsq(A, Y[h:] - Y[h:].mean(axis=0), rcond=None)
    phase = np.arctan2(coef[1], coef[0])  # output ≈ sin(w t + phase)
    return -phase / w, np.hypot(coef[0], coef[1]) / amp


def segment_lag_ms(
    recordings: list[tuple[dict[str, FloatArray], dict[str, FloatArray], float]], max_lag_s: float = 1.0
) -> dict[str, float | None]:
    """Per segment group of :data:`LAG_SEGMENTS`, the delay (ms) of the robot's segment directions behind the
    operator's: ``recordings`` holds (human, robot, dt) with each a dict segment → unit directions (T, 3)
    (:func:`human_segments`, :func:`robot_segments`); the cross-correlation curves of every segment of the
    group and every recording (at its own rate, resampled to lags in seconds) are summed and the peak taken."""
    dts = [dt for *_, dt in recordings]
    step = min(dts) if dts else 1.0
    K = max(1, int(round(max_lag_s / step)))
    lags = np.arange(-K, K + 1) * step
    out: dict[str, float | None] = {}
    for g, segs in LAG_SEGMENTS.items():
        total = np.zeros(2 * K + 1)
        used = False
        for h, r, dt in recordings:
            k = max(1, int(round(max_lag_s / dt)))
            own = np.arange(-k, k + 1) * dt
            for s in segs:
                if s in h and s in r and len(h[s]) > 2:
                    c = xcorr_curve(h[s], r[s], k) * len(h[s])
                    total += np.interp(lags, own, c)
                    used = True
        lag = peak_lag(total, K) if used else None
        # a peak at the window's edge means no alignment within it (a segment the robot does not move)
        out[g] = round(lag * step * 1e3, 1) if lag is not None and abs(lag) < K - 0.5 else None
    return out


def delivered(
    robot: RobotModel,
    recordings: list[tuple[FloatArray, FloatArray, FloatArray]],
    mode: str = "show",
    sinusoid_ms: dict[str, float | None] | None = None,
) -> dict[str, Any]:
    """What a user gets from joint angles on recordings: ``recordings`` holds (p_cam (T, 20, 3) the operator's
    positions, Q (T, n) rad the motion, t (T,) s), the same frames for every motion compared (the lag on the
    mean frame interval). ``fidelity_deg``
    (:meth:`Fidelity.summary` over all frames and segments, ``limb_mean`` over the eight limb segments),
    ``smoothness`` (:func:`smoothness`, arms, legs, trunk) and
    ``lag_ms`` per segment group: ``xcorr`` the delay behind the operator (:func:`segment_lag_ms`) and, when
    given, ``sinusoid_1hz`` the filters' delay on a 1 Hz sinusoid."""
    pairs, errs = [], []
    for p, Q, t in recordings:
        dt = float(np.mean(np.diff(t))) if len(t) > 1 else 1.0
        h = human_segments(p, mode)
        r = robot_segments(robot, Q)
        pairs.append((h, r, dt))
        errs.append({k: np.rad2deg(np.arccos(np.clip(np.sum(v * h[k], axis=1), -1.0, 1.0))) for k, v in r.items()})
    fid = Fidelity({k: np.concatenate([e[k] for e in errs]) for k in errs[0]})
    limbs = [fid.errors_deg[k] for k in (*LAG_SEGMENTS["arms"], *LAG_SEGMENTS["legs"]) if k in fid.errors_deg]
    xc = segment_lag_ms(pairs)
    lag: dict[str, Any] = {
        g: {"xcorr": xc[g], **({"sinusoid_1hz": sinusoid_ms.get(g)} if sinusoid_ms else {})} for g in xc
    }
    if sinusoid_ms and "gain" in sinusoid_ms:
        lag["sinusoid_1hz_gain"] = sinusoid_ms["gain"]
    return {
        "fidelity_deg": {**fid.summary(), "limb_mean": round(float(np.concatenate(limbs).mean()), 2)},
        "smoothness": smoothness([(Q, t) for _, Q, t in recordings], joint_groups(robot)),
        "lag_ms": lag,
    }


def filter_delay_ms(robot: RobotModel, filters: Any, rate_hz: float, freq_hz: float = 1.0) -> dict[str, float | None]:
    """The delay (ms) of the smoother of ``filters`` (a :class:`~kinemimic.filters.FilterSettings`) alone on a
    ``freq_hz`` sinusoid at ``rate_hz``, averaged over each joint group's joints (:func:`sinusoid_delay_s`;
    None where the filter passes less than 5% of it), and ``gain`` per group."""
    from kinemimic.filters import smooth

    g = joint_groups(robot)

    def filt(Q: FloatArray, t: FloatArray) -> FloatArray:
        return smooth(filters, Q, t, rate_hz, g["legs"], g["trunk"])

    d, gain = sinusoid_delay_s(filt, rate_hz, robot.n, freq_hz)
    ok = gain >= 0.05
    out: dict[str, Any] = {
        k: (round(float(d[m & ok].mean()) * 1e3, 1) if (m & ok).any() else None) for k, m in g.items()
    }
    out["gain"] = {k: round(float(gain[m].mean()), 3) for k, m in g.items() if m.any()}
    return out
