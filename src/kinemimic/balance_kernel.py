"""The balance stage's per-frame mathematics (paper §5), compiled with numba: the same steps as
:meth:`kinemimic.balance.Balancer.run` documents, as scalar code looped over frames, with the support phase,
the handover weights and the support leg's drop carried in a state vector between calls.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from kinemimic.retarget.kernel import _cross, _dot, _norm, _unit, ankles_for_up, leg_solve, rotate

# state vector layout: the support phase, the handover weights (left, right), the last frame's time, the
# support detection's baseline, wanted phase and pending time, the support legs' drops and when they were last
# updated, then the last commanded leg joints (left leg's six, right leg's six; NaN before the first frame)
S_SUPPORT, S_WL, S_WR, S_T, S_BASE, S_WANT, S_PEND, S_DROP_L, S_DROP_R, S_DROP_T = range(10)
S_QPREV = 10
STATE_SIZE = 22
DOUBLE, LEFT, RIGHT = 0, 1, 2
STABLE, LIMIT, CORRECTED = 0, 1, 2


@njit(cache=True, inline="always")
def _smooth01(x):
    t = min(max(x, 0.0), 1.0)
    return t * t * (3.0 - 2.0 * t)


@njit(cache=True, inline="always")
def _angle(a, b):
    c = _dot(a, b) / max(_norm(a) * _norm(b), 1e-12)
    return math.acos(min(max(c, -1.0), 1.0))


@njit(cache=True, inline="always")
def _hip_flexion(qi, leg_idx, leg_lo, leg_hi, k):
    """Leg ``k``'s hip pitch (rad) measured positive forward: flexion is the side of the larger range."""
    a = qi[leg_idx[k][2]]
    return -a if -leg_lo[k, 2] > leg_hi[k, 2] else a


@njit(cache=True)
def balance_frames(
    q, t, heights, imu, has_imu, com, anc, st,
    leg_idx, leg_w, leg_lo, leg_hi, leg_t0, leg_s0, leg_n0, leg_L,
    single_on, single_off, debounce, baseline_tau, handover, release_at, max_drop, drop_fade, inset_m,
    ball_radius, center_com, sole_hl, sole_hw, single_max_flex, leg_rate,
    out_stab, out_support, out_v, out_margin, out_short, out_alpha, out_beta, out_gamma,
):  # fmt: skip
    T = q.shape[0]
    ank = np.empty((2, 3))
    hip = np.empty((2, 3))
    dhat = np.empty((2, 3))
    D = np.empty(2)
    D0 = np.empty(2)
    Lk = np.empty(2)
    for k in range(2):
        Lk[k] = leg_L[k, 0] + leg_L[k, 1]
    ex = np.zeros(3)
    ex[0] = 1.0
    ey = np.zeros(3)
    ey[1] = 1.0
    leg4 = np.empty(4)
    hip4 = np.empty(4)
    a2 = np.empty(2)
    drop_last = st[S_DROP_T] if not math.isnan(st[S_DROP_T]) else t[0]
    for i in range(T):
        # ---- support phase (the operator's feet heights, baseline, debounce, hysteresis, handover)
        dt = 0.0 if math.isnan(st[S_T]) else max(t[i] - st[S_T], 0.0)
        st[S_T] = t[i]
        dh = heights[i, 0] - heights[i, 1]
        if math.isnan(st[S_BASE]):
            st[S_BASE] = min(max(dh, -single_off), single_off)
        d = dh - st[S_BASE]
        sup = int(st[S_SUPPORT])
        if sup == DOUBLE:
            if abs(d) < single_off:
                st[S_BASE] += min(dt / baseline_tau, 1.0) * d
            want = RIGHT if d > single_on else (LEFT if d < -single_on else DOUBLE)
            # a bend, a crouch or a lunge (the support leg's hip flexed) is no stance to stand on one leg from
            if want != DOUBLE and _hip_flexion(q[i], leg_idx, leg_lo, leg_hi, 0 if want == LEFT else 1) > (
                single_max_flex
            ):
                want = DOUBLE
            if want != DOUBLE and want == int(st[S_WANT]):
                st[S_PEND] += dt
            else:
                st[S_PEND] = 0.0
            st[S_WANT] = want
            if want != DOUBLE and st[S_PEND] >= debounce:
                sup = want
        elif sup == RIGHT and d < single_off:
            sup = DOUBLE
        elif sup == LEFT and d > -single_off:
            sup = DOUBLE
        st[S_SUPPORT] = sup
        rate = dt / max(handover, 1e-6)
        tl = 1.0 if sup == LEFT else 0.0
        tr = 1.0 if sup == RIGHT else 0.0
        st[S_WL] += min(max(tl - st[S_WL], -rate), rate)
        st[S_WR] += min(max(tr - st[S_WR], -rate), rate)
        wl = st[S_WL]
        wr = st[S_WR]
        out_support[i] = sup

        # ---- the feet, their legs' lengths
        c = com[i]
        for k in range(2):
            for j in range(3):
                hip[k, j] = anc[i, 2 * k, j]
                ank[k, j] = anc[i, 2 * k + 1, j]
            dv = ank[k] - hip[k]
            D0[k] = _norm(dv)
            D[k] = D0[k]
            for j in range(3):
                dhat[k, j] = dv[j] / D0[k]
        a_l0 = ank[0].copy()
        a_r0 = ank[1].copy()
        if center_com:
            v0 = _unit(c - 0.5 * (a_l0 + a_r0))
        else:
            v0 = ey * 0.0
            v0[2] = 1.0
        lift_l = _dot(a_l0 - a_r0, v0)
        w_single = max(wl, wr)
        rel = release_at
        for k in range(2):
            o = 1 - k
            lift = lift_l if k == 0 else -lift_l
            w_other = wr if k == 0 else wl
            keep = lift * (1.0 - _smooth01((w_other - rel) / (1.0 - rel))) if lift > 0 else 0.0
            cos_k = max(-_dot(dhat[k], v0), 0.2)
            want_d = D[k] + keep / cos_k
            spare = max(want_d - Lk[k], 0.0)
            D[k] = min(max(want_d, 0.05 * Lk[k]), Lk[k])
            ank[k] = hip[k] + D[k] * dhat[k]
            cos_o = max(-_dot(dhat[o], v0), 0.2)
            D[o] = min(max(D[o] - spare * cos_k / cos_o, 0.05 * Lk[o]), Lk[o])
            ank[o] = hip[o] + D[o] * dhat[o]

        # ---- V (eq. 3), single-leg V, the side-fall test (eq. 4-6)
        line = ank[1] - ank[0]
        v_double = _unit(_cross(line, _cross(c - ank[0], line)))
        v_left = _unit(c - ank[0])
        v_right = _unit(c - ank[1])
        wd = 1.0 - wl - wr
        v = _unit(wd * v_double + wl * v_left + wr * v_right)
        alpha = _angle(c - ank[1], v_double)
        beta = _angle(c - ank[0], v_double)
        gamma = _angle(c - ank[1], c - ank[0])
        h = max(_norm(c - 0.5 * (ank[0] + ank[1])), 1e-6)
        tol = math.asin(min(max(ball_radius / h, 0.0), 1.0))
        excess = alpha + beta - gamma
        lam = _dot(c - ank[0], line) / max(_dot(line, line), 1e-12)
        stab = STABLE
        if min(alpha, beta) < tol and excess < 2 * tol:
            stab = LIMIT
        unstable = excess >= 2 * tol and (lam < 0 or lam > 1)
        single = wd < 0.5
        if single and stab == LIMIT:
            stab = STABLE
        fix = unstable and not single
        near_left = lam < 0.5
        support_pt = ank[0].copy() if near_left else ank[1].copy()
        inward = _unit(line if near_left else -line)
        inset = min(inset_m, 0.25 * _norm(line))
        if fix:
            v = _unit(c - (support_pt + inset * inward))
            stab = CORRECTED
        out_stab[i] = stab
        out_alpha[i] = alpha
        out_beta[i] = beta
        out_gamma[i] = gamma

        # ---- IMU (§5.4), the feet against the ground plane, the support leg's drop (held, then faded)
        sole_up = v
        if has_imu:
            sole_up = rotate(ey, imu[i, 1], rotate(ex, imu[i, 0], v))
        base = ank[0].copy() if wl >= wr else ank[1].copy()
        step_lr = _dot(ank[0] - ank[1], sole_up)
        double = w_single == 0.0 and not fix
        if double:
            base = ank[0].copy() if step_lr <= 0 else ank[1].copy()
        if fix:
            base = support_pt
        for k in range(2):
            o = 1 - k
            lift = lift_l if k == 0 else -lift_l
            w_other = wr if k == 0 else wl
            w_self = wl if k == 0 else wr
            far = (not near_left) if k == 0 else near_left
            higher = step_lr > 1e-6 if k == 0 else step_lr < -1e-6
            active = far if fix else ((w_other > w_self) or (double and higher))
            height = _dot(ank[k] - base, sole_up)
            target = max(lift, 0.0) * _smooth01((w_other - rel) / (1.0 - rel))
            if active:
                delta_h = target - height
            else:
                delta_h = -height if height < 0 else 0.0
            cos_k = max(-_dot(dhat[k], sole_up), 0.2)
            want_d = D[k] - delta_h / cos_k
            spare = max(want_d - Lk[k], 0.0) * cos_k
            D[k] = min(max(want_d, 0.05 * Lk[k]), Lk[k])
            ank[k] = hip[k] + D[k] * dhat[k]
            cos_o = max(-_dot(dhat[o], sole_up), 0.2)
            pre_release = active and (w_other < rel) and not fix
            need = min(spare, max_drop) if pre_release else 0.0
            sd = S_DROP_L if k == 0 else S_DROP_R
            st[sd] = max(need, st[sd] - drop_fade * max(t[i] - drop_last, 0.0))
            D[o] = min(max(D[o] - st[sd] / cos_o, 0.05 * Lk[o]), Lk[o])
            ank[o] = hip[o] + D[o] * dhat[o]
        drop_last = t[i]

        # ---- the legs at their new lengths (§4.3), then the ankles so each sole is normal to V (§5.2)
        short = 0.0
        for k in range(2):
            idx = leg_idx[k]
            short = max(short, abs(D[k] - D0[k]))
            if abs(D[k] - D0[k]) > 1e-6:
                n = rotate(leg_w[k, 0], q[i, idx[0]], rotate(leg_w[k, 1], q[i, idx[1]], leg_n0[k]))
                leg_solve(
                    leg_w[k],
                    leg_lo[k],
                    leg_hi[k],
                    leg_t0[k],
                    leg_s0[k],
                    leg_n0[k],
                    leg_L[k, 0],
                    leg_L[k, 1],
                    dhat[k],
                    n,
                    D[k] / Lk[k],
                    hip4,
                )
                # within the limits now, so the ankles below are set for the pose the servos will take
                q[i, idx[2]] = min(max(hip4[2], leg_lo[k, 2]), leg_hi[k, 2])
                q[i, idx[3]] = min(max(hip4[3], leg_lo[k, 3]), leg_hi[k, 3])
        out_short[i] = short
        for k in range(2):
            idx = leg_idx[k]
            for j in range(4):
                leg4[j] = q[i, idx[j]]
            ankles_for_up(leg_w[k], leg_lo[k], leg_hi[k], leg4, sole_up, a2)
            exc = max(a2[0] - leg_hi[k, 4], 0.0) + min(a2[0] - leg_lo[k, 4], 0.0)
            if exc != 0.0:
                sgn = 1.0 if _dot(leg_w[k, 4], leg_w[k, 2]) >= 0 else -1.0
                q[i, idx[2]] = min(max(q[i, idx[2]] + sgn * exc, leg_lo[k, 2]), leg_hi[k, 2])
                leg4[2] = q[i, idx[2]]
                ankles_for_up(leg_w[k], leg_lo[k], leg_hi[k], leg4, sole_up, a2)
            q[i, idx[4]] = a2[0]
            q[i, idx[5]] = a2[1]

        # ---- the model's margin: the COM's projection along V against the feet
        line = ank[1] - ank[0]
        Lsq = max(_dot(line, line), 1e-12)
        r_ = c - ank[0]
        r_ = r_ - v * _dot(r_, v)
        lam2 = _dot(r_, line) / Lsq
        Ll = math.sqrt(Lsq)
        if wd >= 0.5:
            along = min(lam2 * Ll + sole_hw, (1 - lam2) * Ll + sole_hw)
            perp = _norm(r_ - lam2 * line)
            out_margin[i] = min(along, sole_hl - perp)
        else:
            foot = ank[0] if wl > wr else ank[1]
            rf = c - foot
            rf = rf - v * _dot(rf, v)
            out_margin[i] = min(sole_hl, sole_hw) - _norm(rf)
        for j in range(3):
            out_v[i, j] = v[j]

        # ---- the legs move at most ``leg_rate`` rad/s (a jump in the skeleton or a sudden correction would throw
        # the robot off its feet): all twelve leg joints scaled by one factor, so the soles stay as set together
        f = 1.0
        if not math.isnan(st[S_QPREV]) and dt > 0.0:
            big = 0.0
            for k in range(2):
                for j in range(6):
                    big = max(big, abs(q[i, leg_idx[k][j]] - st[S_QPREV + 6 * k + j]))
            if big > leg_rate * dt:
                f = leg_rate * dt / big
        for k in range(2):
            for j in range(6):
                if f < 1.0:
                    prev = st[S_QPREV + 6 * k + j]
                    q[i, leg_idx[k][j]] = prev + f * (q[i, leg_idx[k][j]] - prev)
                st[S_QPREV + 6 * k + j] = q[i, leg_idx[k][j]]
    st[S_DROP_T] = drop_last
