"""The pipeline's stages fused into one compiled loop over frames: outlier gate → (mirror) → closed-form
retargeting → moving average → joint limits → velocity limit → the world's up direction and the operator's
ankle heights along it → the COM and the feet → balance → limits → calibration. One call serves a whole
recording (batch) and one frame (streaming): every stage's state lives in arrays the caller keeps, so both paths
run the same code. The smoother is the moving average or the One Euro filter; for the offline zero-phase one the
driver runs :func:`front_frames` with it off, smooths the whole recording, and :func:`back_frames` does the rest.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

from kinemimic._jit import njit, prange
from kinemimic.balance.kernel import balance_frame, store
from kinemimic.balance.kernel import params_from as balance_params_from
from kinemimic.balance.kernel import scratch as balance_scratch
from kinemimic.filters import average_frame, euro_frame, gate_frame, velocity_frame
from kinemimic.retarget.kernel import RetargetParams, retarget_parts, select_branches
from kinemimic.robot.fk_kernel import fk_pose, fk_scratch
from kinemimic.skeleton import MIRROR_INDEX, Joint

_MIRROR = tuple(int(j) for j in MIRROR_INDEX)
_HC, _SC = int(Joint.HIP_CENTER), int(Joint.SHOULDER_CENTER)
_AL, _AR = int(Joint.ANKLE_LEFT), int(Joint.ANKLE_RIGHT)
_SHL, _SHR = int(Joint.SHOULDER_LEFT), int(Joint.SHOULDER_RIGHT)
_HPL, _HPR = int(Joint.HIP_LEFT), int(Joint.HIP_RIGHT)
_LEGS = (int(Joint.KNEE_LEFT), int(Joint.KNEE_RIGHT), _AL, _AR)

#: the up estimator's state: up (x, y, z), time of the last frame, started (0/1)
UP_STATE_SIZE = 5


@njit(cache=True)
def up_frame(p, t, tau, st):
    """One frame of the up estimator: a slow average (time constant ``tau`` s) of the operator's spine
    direction in p (20, 3), so a tilted sensor does not read as a lifted foot while a bow of a few seconds
    hardly moves it. Returns the unit up (a tuple); state ``st`` (:data:`UP_STATE_SIZE`,)."""
    sx = p[_SC, 0] - p[_HC, 0]
    sy = p[_SC, 1] - p[_HC, 1]
    sz = p[_SC, 2] - p[_HC, 2]
    n = max(math.sqrt(sx * sx + sy * sy + sz * sz), 1e-9)
    sx, sy, sz = sx / n, sy / n, sz / n
    if st[4] == 0.0:
        st[0], st[1], st[2], st[3], st[4] = sx, sy, sz, t, 1.0
    a = min(max(t - st[3], 0.0) / tau, 1.0)
    st[0] += a * (sx - st[0])
    st[1] += a * (sy - st[1])
    st[2] += a * (sz - st[2])
    st[3] = t
    m = max(math.sqrt(st[0] * st[0] + st[1] * st[1] + st[2] * st[2]), 1e-12)
    return st[0] / m, st[1] / m, st[2] / m


class FrontConfig(NamedTuple):
    """The settings of the stages before balance: the outlier gate's speed (m/s), margin (m) and persistence
    (frames), the retargeting's :class:`~kinemimic.retarget.kernel.RetargetParams`, whether the moving average
    runs and its window per joint (samples), the joint limits (n,) rad, whether the velocity limit runs and
    its limits (n,) rad/s, the up estimate's time constant (s), the forward kinematics
    (``RobotModel.fk_params``), the model joint ids whose anchors the balance stage needs, and whether the
    One Euro filter runs instead of the moving average, with its minimum cut-offs and betas (n,) and the speed's
    cut-off (Hz) (:func:`~kinemimic.filters.euro_frame`)."""

    max_speed: float
    margin: float
    persist: int
    rp: Any
    avg_on: bool
    windows: Any
    lower: Any
    upper: Any
    vel_on: bool
    v_max: Any
    up_tau: float
    fk: Any
    want: Any
    euro_on: bool
    euro_min: Any
    euro_beta: Any
    euro_d: float


class FrontState(NamedTuple):
    """The state of the stages before balance, carried between calls: the gate's last positions (20, 3), time
    (1,) and jump counts (20,), the arms' branches (2,), the moving average's buffer and position, the velocity
    limit's last pose and time, the up estimate (:data:`UP_STATE_SIZE`,), the One Euro filter's state (n, 2)
    and time (2,)."""

    gate_last: Any
    gate_t: Any
    gate_count: Any
    branch: Any
    avg_buf: Any
    avg_pos: Any
    vel_q: Any
    vel_t: Any
    up: Any
    euro: Any
    euro_t: Any


class FrontOut(NamedTuple):
    """Per frame (T leading): gated positions (20, 3), rejected joints (20,), retargeted angles (n,), filtered
    and limited angles (n,), where a limit bit (n,), the operator's heights and view (4,) (:func:`_heights`),
    the COM (3,) and the anchors (k, 3)."""

    pg: Any
    mask: Any
    raw: Any
    q: Any
    limited: Any
    heights: Any
    com: Any
    anc: Any


class BalanceOut(NamedTuple):
    """Per frame (T leading): the balanced pose and the command (n,) rad, the stability and support states,
    V (3,), the model's margin (m), the legs' shortening (m) and the paper's angles α, β, γ (rad)."""

    q: Any
    command: Any
    stability: Any
    support: Any
    v: Any
    margin: Any
    shortened: Any
    alpha: Any
    beta: Any
    gamma: Any


class BalanceIO(NamedTuple):
    """The balance stage in the fused loop: whether it runs, the IMU's inclination (T, 2) rad and whether there
    is one, its state (an array of one :data:`~kinemimic.balance.records.STATE_DTYPE` record) and settings
    (:class:`~kinemimic.balance.records.BalanceParams`), the calibration offsets (n,) rad, its outputs."""

    on: bool
    imu: Any
    has_imu: bool
    state: Any
    params: Any
    calibration: Any
    out: BalanceOut


@njit(cache=True, inline="always")
def _balance_io(t):
    """The :class:`BalanceIO` from its plain tuple."""
    return BalanceIO(t[0], t[1], t[2], t[3], balance_params_from(t[4]), t[5], BalanceOut(*t[6]))


@njit(cache=True)
def _balance_one(i, q, t, heights, com, anc, limited, lower, upper, bal, scr):
    """Frame i through the balance stage (§5), then the limits (eq. 1) and the calibration offsets (§6.1):
    the balanced pose and the command into ``bal``'s outputs."""
    imu, has_imu, bp, cal, bout = bal.imu, bal.has_imu, bal.params, bal.calibration, bal.out
    out_q, out_cmd = bout.q, bout.command
    row = out_q[i]
    n = row.shape[0]
    for j in range(n):
        row[j] = q[i, j]
    h = heights[i]
    res = balance_frame(row, t[i], h[0], h[1], h[2], h[3], imu[i, 0], imu[i, 1], has_imu, com[i], anc[i],
                        bal.state[0], bp, scr)  # fmt: skip
    store((bout.stability, bout.support, bout.v, bout.margin, bout.shortened, bout.alpha, bout.beta, bout.gamma), i,
          res)  # fmt: skip
    for j in range(n):
        x = min(max(row[j], lower[j]), upper[j])
        if x != row[j]:
            limited[i, j] = True
        out_cmd[i, j] = x + cal[j]


@njit(cache=True)
def _heights(pm, t, tau, up_st, out):
    """The operator's ankle heights (left, right) along the estimated up, how far the body is turned from the
    sensor (rad: the shoulders' and hips' lines against the sensor's x axis, across the depth) and how near the
    legs are to the side of the view (the largest |x| / depth of knees and ankles) into out (4,)."""
    ux, uy, uz = up_frame(pm, t, tau, up_st)
    out[0] = pm[_AL, 0] * ux + pm[_AL, 1] * uy + pm[_AL, 2] * uz
    out[1] = pm[_AR, 0] * ux + pm[_AR, 1] * uy + pm[_AR, 2] * uz
    ax = pm[_SHL, 0] - pm[_SHR, 0] + pm[_HPL, 0] - pm[_HPR, 0]
    az = pm[_SHL, 2] - pm[_SHR, 2] + pm[_HPL, 2] - pm[_HPR, 2]
    out[2] = math.atan2(abs(az), abs(ax))
    e = 0.0
    for j in _LEGS:
        e = max(e, abs(pm[j, 0]) / max(pm[j, 2], 0.3))
    out[3] = e


@njit(cache=True)
def _mirrored(pg, mirror, pm):
    """pm (20, 3) = the operator's mirror image of pg (labels swapped, camera x reflected), or pg itself."""
    for j in range(20):
        k = _MIRROR[j] if mirror else j
        pm[j, 0] = -pg[k, 0] if mirror else pg[k, 0]
        pm[j, 1] = pg[k, 1]
        pm[j, 2] = pg[k, 2]


@njit(cache=True)
def _filter_frame(raw, t, avg_on, avg_buf, avg_pos, windows, lower, upper, vel_on, v_max, vel_q, vel_t, avg,
                  vel_lim, q, lim, cfg, state):  # fmt: skip
    """Moving average (or One Euro), joint limits (eq. 1), velocity limit: raw (n,) → q (n,), where a limit bit
    lim (n,)."""
    if avg_on:
        average_frame(raw, avg_buf, avg_pos, windows, avg)
    elif cfg.euro_on:
        euro_frame(raw, t, state.euro, state.euro_t, cfg.euro_min, cfg.euro_beta, cfg.euro_d, avg)
    else:
        avg[:] = raw
    for j in range(q.shape[0]):
        x = min(max(avg[j], lower[j]), upper[j])
        lim[j] = x != avg[j]
        q[j] = x
    if vel_on:
        velocity_frame(q, t, vel_q, vel_t, v_max, q, vel_lim)


@njit(cache=True)
def front_frames(P, t, mirror, cfg, state, out, bal):
    """Every stage before balance for each frame of P (T, 20, 3) at times t (T,): gated positions ``out_pg``,
    rejected joints ``out_mask`` (T, 20), retargeted angles ``out_raw`` (T, n), filtered and limited angles
    ``out_q`` (T, n), where a limit bit ``out_limited`` (T, n), the operator's ankle heights (left, right) along
    the estimated up, the body's turn from the sensor and the legs' nearness to the view's side ``out_heights``
    (T, 4) (:func:`_heights`), and at ``out_q`` the robot's COM ``out_com`` (T, 3) and the anchors
    of joints ``want`` ``out_anc`` (T, k, 3) (``fk``: ``RobotModel.fk_params``). Returns the number of rejected
    joints. ``cfg``, ``state`` and ``out`` are :class:`FrontConfig`, :class:`FrontState` and :class:`FrontOut`;
    with ``bal`` (:class:`BalanceIO`) on, each frame then goes through the balance stage, the limits and the
    calibration (:func:`_balance_one`). All four come as plain tuples (``kinemimic._jit.plain``): numba types
    those fast at each call; the named records are rebuilt here.
    """
    cfg = FrontConfig(*cfg)
    state = FrontState(*state)
    bal = _balance_io(bal)
    max_speed, margin, persist, rp_plain, avg_on, windows = cfg[0], cfg[1], cfg[2], cfg[3], cfg[4], cfg[5]
    lower, upper, vel_on, v_max, up_tau, fk, want = cfg[6], cfg[7], cfg[8], cfg[9], cfg[10], cfg[11], cfg[12]
    rp = RetargetParams(*rp_plain)
    gate_last, gate_t, gate_count, branch_state, avg_buf, avg_pos, vel_q, vel_t, up_st, _s0, _s1 = state
    out_pg, out_mask, out_raw, out_q, out_limited, out_heights, out_com, out_anc = out
    qpos = fk[11].copy()
    xpos, xmat, anchor = fk_scratch(fk[0].shape[0], fk[7].shape[0])
    bscr = balance_scratch(bal.params)
    n = out_q.shape[1]
    pm = np.empty((20, 3))
    ph = np.empty((20, 3))
    avg = np.empty(n)
    vel_lim = np.empty(n, np.bool_)
    branch_row = np.empty(2, np.int8)
    cand = np.empty((2, 6))
    rejected = 0
    for i in range(P.shape[0]):
        pg = out_pg[i]
        rejected += gate_frame(P[i], t[i], gate_last, gate_t, gate_count, max_speed, margin, persist, pg,
                               out_mask[i])  # fmt: skip
        _mirrored(pg, mirror, pm)
        raw = out_raw[i]
        retarget_parts(pm, pg[3], ph, rp, mirror, raw, cand)
        select_branches(cand, rp, branch_state, raw, branch_row)
        q = out_q[i]
        _filter_frame(raw, t[i], avg_on, avg_buf, avg_pos, windows, lower, upper, vel_on, v_max, vel_q, vel_t, avg,
                      vel_lim, q, out_limited[i], cfg, state)  # fmt: skip
        fk_pose(q, fk, want, qpos, xpos, xmat, anchor, out_com[i], out_anc[i])
        _heights(pm, t[i], up_tau, up_st, out_heights[i])
        if bal.on:
            _balance_one(i, out_q, t, out_heights, out_com, out_anc, out_limited, lower, upper, bal, bscr)
    return rejected


@njit(cache=True, parallel=True)
def front_frames_parallel(P, t, mirror, cfg, state, out, bal):
    """:func:`front_frames` for a whole recording on every core: the same per-frame functions, the stateless
    ones (mirror, the retargeting but for the arms' branch choice, the forward kinematics) spread over the
    frames, the stateful ones (gate, branch choice, filters, up) in order. Same arguments, same results."""
    cfg = FrontConfig(*cfg)
    state = FrontState(*state)
    bal = _balance_io(bal)
    max_speed, margin, persist, rp_plain, avg_on, windows = cfg[0], cfg[1], cfg[2], cfg[3], cfg[4], cfg[5]
    lower, upper, vel_on, v_max, up_tau, fk, want = cfg[6], cfg[7], cfg[8], cfg[9], cfg[10], cfg[11], cfg[12]
    rp = RetargetParams(*rp_plain)
    gate_last, gate_t, gate_count, branch_state, avg_buf, avg_pos, vel_q, vel_t, up_st, _s0, _s1 = state
    out_pg, out_mask, out_raw, out_q, out_limited, out_heights, out_com, out_anc = out
    T = P.shape[0]
    n = out_q.shape[1]
    rejected = 0
    for i in range(T):
        rejected += gate_frame(P[i], t[i], gate_last, gate_t, gate_count, max_speed, margin, persist, out_pg[i],
                               out_mask[i])  # fmt: skip
    pm_all = np.empty((T, 20, 3))
    cand = np.empty((T, 2, 6))
    chunk = 64
    n_chunks = (T + chunk - 1) // chunk
    for c in prange(n_chunks):
        ph = np.empty((20, 3))
        for i in range(c * chunk, min((c + 1) * chunk, T)):
            _mirrored(out_pg[i], mirror, pm_all[i])
            retarget_parts(pm_all[i], out_pg[i, 3], ph, rp_plain, mirror, out_raw[i], cand[i])
    avg = np.empty(n)
    vel_lim = np.empty(n, np.bool_)
    branch_row = np.empty(2, np.int8)
    for i in range(T):
        raw = out_raw[i]
        select_branches(cand[i], rp, branch_state, raw, branch_row)
        _filter_frame(raw, t[i], avg_on, avg_buf, avg_pos, windows, lower, upper, vel_on, v_max, vel_q, vel_t, avg,
                      vel_lim, out_q[i], out_limited[i], cfg, state)  # fmt: skip
        _heights(pm_all[i], t[i], up_tau, up_st, out_heights[i])
    for c in prange(n_chunks):
        qpos = fk[11].copy()
        xpos, xmat, anchor = fk_scratch(fk[0].shape[0], fk[7].shape[0])
        for i in range(c * chunk, min((c + 1) * chunk, T)):
            fk_pose(out_q[i], fk, want, qpos, xpos, xmat, anchor, out_com[i], out_anc[i])
    if bal.on:
        bscr = balance_scratch(bal.params)
        for i in range(T):
            _balance_one(i, out_q, t, out_heights, out_com, out_anc, out_limited, lower, upper, bal, bscr)
    return rejected


@njit(cache=True)
def back_frames(Q, t, cfg, state, out, bal):
    """For angles Q (T, n) already retargeted and smoothed over the whole recording (the offline zero-phase
    path): the joint limits, the velocity limit, the COM and the anchors by forward kinematics, and with ``bal``
    on the balance stage, into ``out`` (whose gated positions and ``heights`` a :func:`front_frames` pass
    with its smoother and velocity limit off has filled). Same arguments as :func:`front_frames`."""
    cfg = FrontConfig(*cfg)
    state = FrontState(*state)
    out = FrontOut(*out)
    bal = _balance_io(bal)
    lower, upper, vel_on, v_max, fk, want = cfg.lower, cfg.upper, cfg.vel_on, cfg.v_max, cfg.fk, cfg.want
    qpos = fk[11].copy()
    xpos, xmat, anchor = fk_scratch(fk[0].shape[0], fk[7].shape[0])
    bscr = balance_scratch(bal.params)
    n = out.q.shape[1]
    avg = np.empty(n)
    vel_lim = np.empty(n, np.bool_)
    for i in range(Q.shape[0]):
        _filter_frame(Q[i], t[i], False, state.avg_buf, state.avg_pos, cfg.windows, lower, upper, vel_on, v_max,
                      state.vel_q, state.vel_t, avg, vel_lim, out.q[i], out.limited[i], cfg, state)  # fmt: skip
        fk_pose(out.q[i], fk, want, qpos, xpos, xmat, anchor, out.com[i], out.anc[i])
        if bal.on:
            _balance_one(i, out.q, t, out.heights, out.com, out.anc, out.limited, lower, upper, bal, bscr)
