"""The balance stage's per-frame mathematics (paper §5), compiled with numba.

:func:`balance_frame` balances one pose in place, in the order of the paper's sections and of the features
beyond it: the trust in the operator's legs, the legs held back or landing, the support phase and the
handover, the feet levelled and planted, the swing foot held on the floor, V (eq. 3) and the side-fall test
(eq. 4–6) with Fig. 7's correction, the IMU's tilt (§5.4), the legs' lengths (Fig. 7), the ankles (§5.2), the
model's margin and the legs' rate limit. Each part is a function of its own, inlined into the frame.

Inputs are named records (:mod:`kinemimic.balance.records`): the settings ``p`` (:class:`BalanceParams`) and
the state ``st`` (one :data:`STATE_DTYPE` record). Poses are rad, positions m in the robot frame, times s.
Vectors are tuples (:mod:`kinemimic.vec`): a frame allocates nothing.
"""

from __future__ import annotations

import math

import numpy as np

from kinemimic._jit import njit
from kinemimic.balance.records import (
    BalanceParams,
    LandingParams,
    ModelParams,
    Scratch,
    SingleParams,
    StanceParams,
    TrustParams,
)
from kinemimic.retarget.kernel import LegGeometry, ankles_t, leg_solve_t
from kinemimic.robot.fk_kernel import fk_pose, fk_scratch
from kinemimic.vec import add, angle, axpy, cross, dot, norm, reject, scale, sub, unit, v3
from kinemimic.vec import rotate as vrot

DOUBLE, LEFT, RIGHT = 0, 1, 2
STABLE, LIMIT, CORRECTED = 0, 1, 2

#: the least cosine between a leg's line and the direction a foot is moved along, so that a height change
#: never asks for an unbounded change of the leg's length
MIN_COS = 0.2
#: the shortest a leg is made, as a fraction of its full length
MIN_LEG = 0.05


# ------------------------------------------------------------------------------------------------- helpers


@njit(cache=True, inline="always")
def _smooth01(x):
    t = min(max(x, 0.0), 1.0)
    return t * t * (3.0 - 2.0 * t)


@njit(cache=True, inline="always")
def _hip_flexion(qi, leg_idx, leg_lo, leg_hi, k):
    """Leg ``k``'s hip pitch (rad) measured positive forward: flexion is the side of the larger range."""
    a = qi[leg_idx[k][2]]
    return -a if -leg_lo[k, 2] > leg_hi[k, 2] else a


@njit(cache=True, inline="always")
def _flexion(qi, leg_idx, leg_lo, leg_hi, k):
    """How far leg ``k`` is from straight (rad): the larger of its hip's flexion and its knee's bend."""
    return max(_hip_flexion(qi, leg_idx, leg_lo, leg_hi, k), abs(qi[leg_idx[k][3]]))


@njit(cache=True, inline="always")
def _set(a, k, v):
    """Row k of an (m, 3) array from the tuple v."""
    a[k, 0] = v[0]
    a[k, 1] = v[1]
    a[k, 2] = v[2]


@njit(cache=True, inline="always")
def params_from(t):
    """The :class:`BalanceParams` from its plain tuple (``kinemimic._jit.plain``)."""
    return BalanceParams(LegGeometry(*t[0]), ModelParams(*t[1]), SingleParams(*t[2]), StanceParams(*t[3]),
                         TrustParams(*t[4]), LandingParams(*t[5]), t[6], t[7], t[8], t[9], t[10])  # fmt: skip


@njit(cache=True, inline="always")
def _ankle_centre(q_row, k, p):
    """Leg ``k``'s vector (m) from its ankle pitch anchor to its ankle's centre at pose ``q_row``: the rest
    vector ``p.ankle_offset[k]`` turned by the hip and the knee (zero where the ankle axes cross)."""
    leg, idx = p.leg, p.leg.idx[k]
    o = v3(p.ankle_offset[k])
    for j in range(3, -1, -1):
        o = vrot(leg.w[k, j], q_row[idx[j]], o)
    return o


@njit(cache=True)
def scratch(p):
    """The work arrays (:class:`Scratch`) of one call of :func:`balance_frame` with settings ``p``."""
    leg_L, fk = p.leg.L, p.fk
    Lk = np.empty(2)
    for k in range(2):
        Lk[k] = leg_L[k, 0] + leg_L[k, 1]
    xpos, xmat, anchor = fk_scratch(fk[0].shape[0], fk[7].shape[0])
    qpos = fk[11].copy()
    return Scratch(np.empty((2, 3)), np.empty((2, 3)), np.empty((2, 3)), np.empty(2), np.empty(2), Lk, qpos, xpos,
                   xmat, anchor)  # fmt: skip


@njit(cache=True)
def _fk(q_row, p, scr, com_row, anc_row):
    """The COM and the anchors of pose ``q_row`` by forward kinematics, into ``com_row`` and ``anc_row``."""
    fk_pose(q_row, p.fk, p.anc_ids, scr.qpos, scr.xpos, scr.xmat, scr.anchor, com_row, anc_row)


@njit(cache=True)
def _solve_leg(q_row, k, d, frac, turn, leg):
    """Leg ``k`` of ``q_row`` solved in closed form (§4.3) for the hip→heel direction ``d`` at ``frac`` of its
    length, in its present leg plane (hip yaw and roll); its hip pitch and knee set within their limits, and
    with ``turn`` the yaw and roll too, for a plane turned to contain a new ``d``."""
    idx = leg.idx[k]
    n = vrot(leg.w[k, 0], q_row[idx[0]], vrot(leg.w[k, 1], q_row[idx[1]], leg.n0[k]))
    if turn:
        n = unit(reject(n, d))
    y, r, pitch, knee = leg_solve_t(leg.w[k], leg.lo[k], leg.hi[k], leg.t0[k], leg.s0[k], leg.n0[k], leg.L[k, 0],
                                    leg.L[k, 1], d, n, frac)  # fmt: skip
    if turn:
        q_row[idx[0]] = min(max(y, leg.lo[k, 0]), leg.hi[k, 0])
        q_row[idx[1]] = min(max(r, leg.lo[k, 1]), leg.hi[k, 1])
    q_row[idx[2]] = min(max(pitch, leg.lo[k, 2]), leg.hi[k, 2])
    q_row[idx[3]] = min(max(knee, leg.lo[k, 3]), leg.hi[k, 3])


# ------------------------------------------------------------------------------------- the operator's legs


@njit(cache=True, inline="always")
def _leg_trust(face, edge, dt, tp, st):
    """How far the operator's legs are trusted (0–1) and the fraction of the way the robot's legs follow
    them this frame: a body turned ``face`` rad from the sensor hides one leg behind the other, legs at
    ``edge`` (|x| / depth) near the side of the view leave it, and the sensor then reports legs that jump
    about. The trust falls fast and returns slowly. Returns (trusted, follow)."""
    trusted = 1.0
    follow = 1.0
    if tp.on > 0.0:
        raw = min(1.0 - _smooth01((face - tp.face_lo) / (tp.face_hi - tp.face_lo)),
                  1.0 - _smooth01((edge - tp.edge_lo) / (tp.edge_hi - tp.edge_lo)))  # fmt: skip
        if math.isnan(st.trust):
            st.trust = raw
        st.trust += min(max(raw - st.trust, -tp.fall * dt), tp.rise * dt)
        trusted = st.trust
        follow = 1.0 if trusted >= 1.0 else min(trusted * trusted * tp.follow_hz * dt, 1.0)
    return trusted, follow


@njit(cache=True, inline="always")
def _follow_or_land(q_row, dt, follow, p, st, scr, com_row, anc_row):
    """The legs this frame: the imitation followed ``follow`` of the way (trust), or, while a high swing foot
    comes down (landing), both legs taken toward the standing pose, the support leg straight and the pelvis
    level, before the weight returns to both feet; after a landing the legs catch up with the imitation at
    the landing's catch-up rate."""
    lp, leg_idx, standing = p.landing, p.leg.idx, p.standing
    landing = lp.lift > 0.0 and st.landing > 0.0
    catching = lp.catch_hz > 0.0 and st.catching > 0.0 and not landing
    if p.trust.on > 0.0 or lp.lift > 0.0:
        f_land = min(lp.hz * dt, 1.0)
        f_k = min(follow, lp.catch_hz * dt) if catching else follow
        gap = 0.0
        for k in range(2):
            for j in range(6):
                jj = leg_idx[k][j]
                h = st.held[k, j]
                if landing:
                    h = standing[jj] if math.isnan(h) else h + f_land * (standing[jj] - h)
                    gap = max(gap, abs(standing[jj] - h))
                else:
                    h = q_row[jj] if (f_k >= 1.0 or math.isnan(h)) else h + f_k * (q_row[jj] - h)
                    gap = max(gap, abs(q_row[jj] - h))
                st.held[k, j] = h
                q_row[jj] = h
        if landing or f_k < 1.0:
            _fk(q_row, p, scr, com_row, anc_row)
        low = st.lift < lp.lift and not (lp.reach > 0.0 and st.reach > lp.reach)
        if landing and (low or gap < lp.done):
            # the swing foot is low (or the legs stand): the weight returns to both feet as usual, and the legs
            # catch up with the imitation for at most a second
            st.landing = 0.0
            st.landed = 1.0
            st.catching = 1.0
        elif catching:
            st.catching = 0.0 if gap < lp.done else st.catching - dt


# --------------------------------------------------------------------------- support phase (§5.4), handover


@njit(cache=True, inline="always")
def _support_phase(q_row, dh, dt, trusted, p, st):
    """The support phase from the operator's feet heights' difference ``dh`` (left − right, m) against a
    slowly learnt baseline, with a debounce and hysteresis. Single support starts only from a nearly straight
    support leg (a bend, a squat or a lunge is no stance to stand on one leg from), a robot not already
    crouched on that leg and trusted legs; it ends when the feet meet, the support leg flexes, the trust falls
    or a landing is done. A swing foot still high at the end lands first. Returns the phase."""
    sp, leg, lp = p.single, p.leg, p.landing
    if math.isnan(st.baseline):
        st.baseline = min(max(dh, -sp.off), sp.off)
    d = dh - st.baseline
    sup = int(st.support)
    wl_now, wr_now = st.w_left, st.w_right
    if sup == DOUBLE:
        if abs(d) < sp.off:
            st.baseline += min(dt / sp.baseline_tau, 1.0) * d
        want = RIGHT if d > sp.on else (LEFT if d < -sp.on else DOUBLE)
        if want != DOUBLE and _flexion(q_row, leg.idx, leg.lo, leg.hi, 0 if want == LEFT else 1) > sp.max_flex:
            want = DOUBLE
        # the robot's own support knee (its last command): the handover crouches it further
        if want != DOUBLE and abs(st.q_prev[0 if want == LEFT else 1, 3]) > sp.max_crouch:
            want = DOUBLE
        if trusted < sp.min_trust:
            want = DOUBLE
        if want != DOUBLE and want == int(st.want):
            st.pending += dt
        else:
            st.pending = 0.0
        st.want = want
        if want != DOUBLE and st.pending >= sp.debounce:
            sup = want
    elif st.landing > 0.0:
        pass
    elif (
        (sup == RIGHT and d < sp.off)
        or (sup == LEFT and d > -sp.off)
        # a squat or a deep bend on the support leg (a robot crouched on one leg topples)
        or _flexion(q_row, leg.idx, leg.lo, leg.hi, 0 if sup == LEFT else 1) > sp.end_flex
        or trusted < sp.end_trust
        or st.landed > 0.0
    ):
        high = st.lift > lp.lift or (lp.reach > 0.0 and st.reach > lp.reach)
        if lp.lift > 0.0 and not st.landed > 0.0 and high and max(wl_now, wr_now) >= 1.0:
            st.landing = 1.0  # the swing foot is high: it comes down first, still on one foot
        else:
            # back on both feet: the next lift must again be held ``debounce`` before single support
            sup = DOUBLE
            st.want = DOUBLE
            st.pending = 0.0
            st.landed = 0.0
    st.support = sup
    return sup


@njit(cache=True, inline="always")
def _handover(sup, dt, sp, st):
    """The handover weights (left, right; 0–1) moved toward the support phase ``sup`` over ``handover`` s."""
    rate = dt / max(sp.handover, 1e-6)
    tl = 1.0 if sup == LEFT else 0.0
    tr = 1.0 if sup == RIGHT else 0.0
    st.w_left += min(max(tl - st.w_left, -rate), rate)
    st.w_right += min(max(tr - st.w_right, -rate), rate)
    return st.w_left, st.w_right


# ------------------------------------------------------------------------------------------ planted stance


@njit(cache=True, inline="always")
def _level_step(q_row, wl, wr, p, scr, com_row, anc_row):
    """A step the legs could not level in double support (a lunge, a deep uneven bend): both legs taken toward
    the standing pose, in one step, until the feet differ by at most ``max_step`` along the COM's direction."""
    max_step, leg_idx, standing = p.stance.max_step, p.leg.idx, p.standing
    if wl == 0.0 and wr == 0.0 and max_step > 0.0:
        c0 = v3(com_row)
        f_l = add(v3(anc_row[1]), _ankle_centre(q_row, 0, p))
        f_r = add(v3(anc_row[3]), _ankle_centre(q_row, 1, p))
        mid = scale(add(f_l, f_r), 0.5)
        up0 = unit(sub(c0, mid)) if p.model.center_com else (0.0, 0.0, 1.0)
        step_h = abs(dot(sub(f_l, f_r), up0))
        if step_h > max_step:
            f_s = max_step / step_h
            for k in range(2):
                for j in range(6):
                    jj = leg_idx[k][j]
                    q_row[jj] = standing[jj] + f_s * (q_row[jj] - standing[jj])
            _fk(q_row, p, scr, com_row, anc_row)


@njit(cache=True)
def _plant_yaw(q_row, dt, released, st, p):
    """Hold the feet's relative yaw (the hip yaws' difference, signed by their axes) to at most the stance's
    yaw rate unless the swing foot is ``released``; the held-back part is taken off both hip yaws, half each
    (the pelvis turns over the planted feet instead). Returns True when the legs changed."""
    leg = p.leg
    il, ir = leg.idx[0][0], leg.idx[1][0]
    sl = 1.0 if leg.w[0, 0, 2] >= 0 else -1.0
    sr = 1.0 if leg.w[1, 0, 2] >= 0 else -1.0
    psi = sl * q_row[il] - sr * q_row[ir]
    if released or math.isnan(st.stance_yaw):
        st.stance_yaw = psi
        return False
    lim = p.stance.yaw_rate * dt
    d = psi - st.stance_yaw
    kept = min(max(d, -lim), lim)
    st.stance_yaw += kept
    back = d - kept
    if abs(back) < 1e-4:
        return False
    # half each; what one hip's limit refuses, the other takes
    psi_new = st.stance_yaw
    q_row[il] = min(max(q_row[il] - sl * 0.5 * back, leg.lo[0, 0]), leg.hi[0, 0])
    q_row[ir] = min(max(sr * (sl * q_row[il] - psi_new), leg.lo[1, 0]), leg.hi[1, 0])
    q_row[il] = min(max(sl * (psi_new + sr * q_row[ir]), leg.lo[0, 0]), leg.hi[0, 0])
    return True


@njit(cache=True)
def _plant(q_row, dt, released, com_row, anc_row, st, p):
    """Hold the stance: the left ankle's place from the right one across the ground plane (normal: from the
    feet's midpoint to the COM; axes: the feet's mean heading) moves at most the stance's rate toward the
    imitated one, and never brings the soles closer side by side than their widths and ``feet_gap``, unless
    the swing foot is ``released``. What is held back moves both ankles by half each, in opposite directions,
    and both legs are solved again in closed form for their new hip→ankle lines (§4.3). Returns True when the
    legs changed."""
    leg = p.leg
    a_l = v3(anc_row[1])
    a_r = v3(anc_row[3])
    g = unit(sub(v3(com_row), scale(add(a_l, a_r), 0.5))) if p.model.center_com else (0.0, 0.0, 1.0)
    heading = add(vrot(leg.w[0, 0], q_row[leg.idx[0][0]], (1.0, 0.0, 0.0)),
                  vrot(leg.w[1, 0], q_row[leg.idx[1][0]], (1.0, 0.0, 0.0)))  # fmt: skip
    e1 = unit(reject(heading, g))
    e2 = cross(g, e1)
    s = sub(a_l, a_r)
    s1, s2 = dot(s, e1), dot(s, e2)
    if released or math.isnan(st.stance[0]):
        st.stance[0] = s1
        st.stance[1] = s2
        if released:
            return False
    d1, d2 = s1 - st.stance[0], s2 - st.stance[1]
    step = math.sqrt(d1 * d1 + d2 * d2)
    lim = p.stance.rate * dt
    f = lim / step if step > lim else 1.0
    st.stance[0] += f * d1
    # feet that touch or cross stand on a support too narrow to balance over, and collide
    st.stance[1] = max(st.stance[1] + f * d2, 2.0 * p.model.sole_hw + p.stance.feet_gap)
    b1, b2 = s1 - st.stance[0], s2 - st.stance[1]
    if b1 * b1 + b2 * b2 < 1e-8:
        return False
    # the part of the imitated placement that is held back, half on each ankle
    back = scale(add(scale(e1, b1), scale(e2, b2)), 0.5)
    for k in range(2):
        hip = v3(anc_row[2 * k])
        ank = sub(v3(anc_row[2 * k + 1]), back) if k == 0 else add(v3(anc_row[2 * k + 1]), back)
        dv = sub(ank, hip)
        dh = unit(dv)
        Lk = leg.L[k, 0] + leg.L[k, 1]
        _solve_leg(q_row, k, dh, min(norm(dv) / Lk, 1.0), True, leg)
    return True


@njit(cache=True, inline="always")
def _planted_stance(q_row, dt, wl, wr, p, st, scr, com_row, anc_row):
    """While both feet bear weight they cannot move against each other (friction holds them; pushing them
    apart tips the robot): their placement and relative yaw follow the imitation at most the stance's rates,
    until the swing foot is released; on one foot the body turns over it at most ``support_yaw_rate``."""
    sn, leg = p.stance, p.leg
    if sn.rate > 0.0:
        released = max(wl, wr) >= p.single.release_at
        y_l, y_r = q_row[leg.idx[0][0]], q_row[leg.idx[1][0]]
        yawed = _plant_yaw(q_row, dt, released, st, p)
        if yawed:
            # the ankles turned with the hip yaws (about the yaw axis through the hip: near enough for the
            # placement below; the forward kinematics after it is exact)
            for k in range(2):
                dy = q_row[leg.idx[k][0]] - (y_l if k == 0 else y_r)
                h_k = v3(anc_row[2 * k])
                _set(anc_row, 2 * k + 1, add(h_k, vrot(leg.w[k, 0], dy, sub(v3(anc_row[2 * k + 1]), h_k))))
        if _plant(q_row, dt, released, com_row, anc_row, st, p) or yawed:
            _fk(q_row, p, scr, com_row, anc_row)
        if released and sn.support_yaw_rate > 0.0 and not math.isnan(st.q_prev[0, 0]):
            ks = 0 if wl > wr else 1
            jy = leg.idx[ks][0]
            prev = st.q_prev[ks, 0]
            lim = sn.support_yaw_rate * dt
            y = min(max(q_row[jy], prev - lim), prev + lim)
            if y != q_row[jy]:
                q_row[jy] = y
                _fk(q_row, p, scr, com_row, anc_row)


# ---------------------------------------------------------------------------------- the feet and the legs


@njit(cache=True, inline="always")
def _feet(q_row, anc_row, p, scr):
    """The feet (the ankles' centres) and the hips (their pitch anchors moved by the same vector, so that a
    leg's hip→heel line and length stay those of its pitch anchors), the legs' hip→heel directions and
    lengths into ``scr``."""
    ank, hip, dhat, D, D0 = scr.ank, scr.hip, scr.dhat, scr.D, scr.D0
    for k in range(2):
        o = _ankle_centre(q_row, k, p)
        for j in range(3):
            hip[k, j] = anc_row[2 * k, j] + o[j]
            ank[k, j] = anc_row[2 * k + 1, j] + o[j]
        dv = sub(ank[k], hip[k])
        D0[k] = norm(dv)
        D[k] = D0[k]
        _set(dhat, k, (dv[0] / D0[k], dv[1] / D0[k], dv[2] / D0[k]))


@njit(cache=True, inline="always")
def _swing_height(c, wl, wr, p, st, scr):
    """The left foot's height over the right along ``v0`` (from the feet's midpoint to the COM, or up), and on
    one foot the swing foot's height over the support sole along the support foot → COM line (``st.lift``)
    with the part of it its leg could not take back by straightening (``st.reach``). Returns (v0, lift_l)."""
    ank, dhat, D0, Lk = scr.ank, scr.dhat, scr.D0, scr.Lk
    a_l0 = v3(ank[0])
    a_r0 = v3(ank[1])
    if p.model.center_com:
        # the COM's place across the feet: within the band it is left where it is, V then square to the
        # segment and the feet level without a leg changing its length; the band closes while a lift is
        # held for single support and over the handover, so the weight leaves from the middle
        mid = scale(add(a_l0, a_r0), 0.5)
        across = unit(sub(a_l0, a_r0))
        off = dot(sub(c, mid), across)
        held = min(st.pending / max(p.single.debounce, 1e-6), 1.0)
        band = p.model.center_band * max(1.0 - max(wl, wr), 0.0) * (1.0 - held)
        v0 = unit(sub(c, axpy(mid, min(max(off, -band), band), across)))
    else:
        v0 = (0.0, 0.0, 1.0)
    lift_l = dot(sub(a_l0, a_r0), v0)
    st.lift = 0.0
    st.reach = 0.0
    if max(wl, wr) > 0.0:
        u_s = unit(sub(c, a_l0 if wl > wr else a_r0))
        h_s = dot(sub(a_l0, a_r0), u_s)
        st.lift = h_s if wr > wl else -h_s
        # a straight leg swung forward or out: that much would have to come off the support leg
        ksw = 0 if wr > wl else 1
        st.reach = st.lift - (Lk[ksw] - D0[ksw]) * max(-dot(dhat[ksw], u_s), 0.0)
    return v0, lift_l


@njit(cache=True, inline="always")
def _hold_swing_foot(t_i, drop_last, wl, wr, v0, lift_l, sp, st, scr):
    """Until release, a rigid robot on two flat feet cannot shift its COM sideways with its ankles alone: the
    higher foot is held on the floor by lengthening its leg, and what that leg cannot give comes off the
    other (support) leg, at most ``max_drop``; once the swing foot is released that shortening fades at half
    ``drop_fade``."""
    ank, hip, dhat, D, Lk = scr.ank, scr.hip, scr.dhat, scr.D, scr.Lk
    rel = sp.release_at
    w_single = max(wl, wr)
    for k in range(2):
        o = 1 - k
        lift = lift_l if k == 0 else -lift_l
        w_other = wr if k == 0 else wl
        keep = lift * (1.0 - _smooth01((w_other - rel) / (1.0 - rel))) if lift > 0 else 0.0
        cos_k = max(-dot(dhat[k], v0), MIN_COS)
        want_d = D[k] + keep / cos_k
        spare = max(want_d - Lk[k], 0.0)
        D[k] = min(max(want_d, MIN_LEG * Lk[k]), Lk[k])
        _set(ank, k, axpy(hip[k], D[k], dhat[k]))
        cos_o = max(-dot(dhat[o], v0), MIN_COS)
        short_o = min(spare * cos_k, sp.max_drop)
        prev_keep = st.keep[k] if not math.isnan(st.keep[k]) else 0.0
        if w_single >= rel and w_other > (wl if k == 0 else wr):
            short_o = max(short_o, prev_keep - 0.5 * sp.drop_fade * max(t_i - drop_last, 0.0))
        st.keep[k] = short_o
        D[o] = min(max(D[o] - short_o / cos_o, MIN_LEG * Lk[o]), Lk[o])
        _set(ank, o, axpy(hip[o], D[o], dhat[o]))


# ------------------------------------------------------------------- V (eq. 3) and the side-fall test (4-6)


@njit(cache=True, inline="always")
def _vector_v(c, wl, wr, ank):
    """Eq. (3): ``V = P_L P_R × (P_L COM × P_L P_R)``, perpendicular to the segment between the feet through
    the COM; on one leg ``V = P_support → COM``; the handover blends them. Returns (V, V of double support,
    the double support's weight)."""
    line = sub(ank[1], ank[0])
    v_double = unit(cross(line, cross(sub(c, ank[0]), line)))
    v_left = unit(sub(c, ank[0]))
    v_right = unit(sub(c, ank[1]))
    wd = 1.0 - wl - wr
    v = unit(add(add(scale(v_double, wd), scale(v_left, wl)), scale(v_right, wr)))
    return v, v_double, wd


@njit(cache=True, inline="always")
def _side_fall(c, v_double, wd, mp, ank):
    """Eq. (4–6): α = ∠(P_R COM, V), β = ∠(P_L COM, V), γ = ∠(P_R COM, P_L COM) class the pose stable
    (α + β = γ), at the limit (α or β within the COM ball's angle) or unstable (α + β > γ, the COM outside the
    segment), the COM a ball of ``ball_radius`` (§5.1). Returns (stability, unstable, λ along the segment, α,
    β, γ); on one leg a pose at the limit counts as stable."""
    line = sub(ank[1], ank[0])
    alpha = angle(sub(c, ank[1]), v_double)
    beta = angle(sub(c, ank[0]), v_double)
    gamma = angle(sub(c, ank[1]), sub(c, ank[0]))
    h = max(norm(sub(c, scale(add(ank[0], ank[1]), 0.5))), 1e-6)
    tol = math.asin(min(max(mp.ball_radius / h, 0.0), 1.0))
    excess = alpha + beta - gamma
    lam = dot(sub(c, ank[0]), line) / max(dot(line, line), 1e-12)
    stab = STABLE
    if min(alpha, beta) < tol and excess < 2 * tol:
        stab = LIMIT
    unstable = excess >= 2 * tol and (lam < 0 or lam > 1)
    if wd < 0.5 and stab == LIMIT:
        stab = STABLE
    return stab, unstable, lam, alpha, beta, gamma


@njit(cache=True, inline="always")
def _nearer_foot(lam, ank):
    """The foot nearer the COM's place ``lam`` along the segment between the feet: (whether it is the left,
    its position)."""
    near_left = lam < 0.5
    return near_left, (v3(ank[0]) if near_left else v3(ank[1]))


@njit(cache=True, inline="always")
def _correct(c, near_left, support_pt, mp, ank):
    """Fig. 7: an unstable pose gets V through the nearer foot ``support_pt``, just inside the segment
    (``inset``)."""
    line = sub(ank[1], ank[0])
    inward = unit(line if near_left else scale(line, -1.0))
    inset = min(mp.inset, 0.25 * norm(line))
    return unit(sub(c, axpy(support_pt, inset, inward)))


@njit(cache=True, inline="always")
def _imu_tilt(v, has_imu, imu_r, imu_p):
    """§5.4: the measured inclination (roll, pitch, rad) added to V: the soles' normal."""
    if has_imu:
        return vrot((0.0, 1.0, 0.0), imu_p, vrot((1.0, 0.0, 0.0), imu_r, v))
    return v


# ------------------------------------------------------------------------- leg shortening (Fig. 7), ankles


@njit(cache=True, inline="always")
def _shorten_legs(t_i, drop_last, wl, wr, lift_l, fix, near_left, support_pt, sole_up, sp, st, scr):
    """Fig. 7's leg shortening by the leg-length mechanism of §4.3, against the ground plane normal to
    ``sole_up``: the far leg of a corrected pose is shortened until its foot reaches the plane; in double
    support the higher foot is brought down; in a handover the swing foot is held on the floor by dropping
    the support leg (held until release, then faded) and, once released, rises to its imitated lift (at
    least ``swing_clearance``); a drop fading out that would push a foot below the other's sole shortens that
    foot's leg instead, so the feet stay level."""
    ank, hip, dhat, D, Lk = scr.ank, scr.hip, scr.dhat, scr.D, scr.Lk
    rel = sp.release_at
    w_single = max(wl, wr)
    base = v3(ank[0]) if wl >= wr else v3(ank[1])
    step_lr = dot(sub(ank[0], ank[1]), sole_up)
    double = w_single == 0.0 and not fix
    if double:
        base = v3(ank[0]) if step_lr <= 0 else v3(ank[1])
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
        height = dot(sub(ank[k], base), sole_up)
        target = max(lift, sp.swing_clearance) * _smooth01((w_other - rel) / (1.0 - rel))
        if active:
            delta_h = target - height
        else:
            delta_h = -height if height < 0 else 0.0
        cos_k = max(-dot(dhat[k], sole_up), MIN_COS)
        want_d = D[k] - delta_h / cos_k
        spare = max(want_d - Lk[k], 0.0) * cos_k
        D[k] = min(max(want_d, MIN_LEG * Lk[k]), Lk[k])
        _set(ank, k, axpy(hip[k], D[k], dhat[k]))
        cos_o = max(-dot(dhat[o], sole_up), MIN_COS)
        pre_release = active and (w_other < rel) and not fix
        # what the swing foot's hold already took off the other leg for this one (written this frame)
        need = min(spare, max(sp.max_drop - st.keep[k], 0.0)) if pre_release else 0.0
        fade = 0.5 * sp.drop_fade if w_single >= rel else sp.drop_fade
        st.drop[k] = max(need, st.drop[k] - fade * max(t_i - drop_last, 0.0))
        D[o] = min(max(D[o] - st.drop[k] / cos_o, MIN_LEG * Lk[o]), Lk[o])
        _set(ank, o, axpy(hip[o], D[o], dhat[o]))
        if st.drop[k] > need and (active or w_single < rel):
            # the drop fading out is more than the swing foot needs (or, back on both feet, needed at all)
            below = (target if active else 0.0) - dot(sub(ank[k], ank[o]), sole_up)
            if below > 0.0:
                D[k] = min(max(D[k] - below / cos_k, MIN_LEG * Lk[k]), Lk[k])
                _set(ank, k, axpy(hip[k], D[k], dhat[k]))
    st.drop_t = t_i


@njit(cache=True, inline="always")
def _legs_at_lengths(q_row, leg, scr):
    """Each leg whose length changed solved again in closed form (§4.3), within its limits, so the ankles are
    set for the pose the servos will take. Returns the largest change of a leg's length (m)."""
    dhat, D, D0, Lk = scr.dhat, scr.D, scr.D0, scr.Lk
    short = 0.0
    for k in range(2):
        short = max(short, abs(D[k] - D0[k]))
        if abs(D[k] - D0[k]) > 1e-6:
            _solve_leg(q_row, k, v3(dhat[k]), D[k] / Lk[k], False, leg)
    return short


@njit(cache=True, inline="always")
def _ankles(q_row, sole_up, leg):
    """§5.2: both ankles (pitch, roll) in closed form so each sole's normal is parallel to ``sole_up``; past
    the ankle pitch's limit (a deep bow) the parallel hip pitch takes the rest, so the sole still lies flat."""
    for k in range(2):
        idx = leg.idx[k]
        w, lo, hi = leg.w[k], leg.lo[k], leg.hi[k]
        a0, a1 = ankles_t(w, lo, hi, q_row[idx[0]], q_row[idx[1]], q_row[idx[2]], q_row[idx[3]], sole_up)
        exc = max(a0 - hi[4], 0.0) + min(a0 - lo[4], 0.0)
        if exc != 0.0:
            sgn = 1.0 if dot(w[4], w[2]) >= 0 else -1.0
            q_row[idx[2]] = min(max(q_row[idx[2]] + sgn * exc, lo[2]), hi[2])
            a0, a1 = ankles_t(w, lo, hi, q_row[idx[0]], q_row[idx[1]], q_row[idx[2]], q_row[idx[3]], sole_up)
        q_row[idx[4]] = a0
        q_row[idx[5]] = a1


@njit(cache=True, inline="always")
def _margin(c, v, wl, wr, wd, mp, ank):
    """The model's margin (m, negative outside): the COM's projection along V against the support area, the
    segment between the feet widened by the soles, or on one leg the support sole."""
    line = sub(ank[1], ank[0])
    Lsq = max(dot(line, line), 1e-12)
    r_ = sub(c, ank[0])
    r_ = sub(r_, scale(v, dot(r_, v)))
    lam2 = dot(r_, line) / Lsq
    Ll = math.sqrt(Lsq)
    if wd >= 0.5:
        along = min(lam2 * Ll + mp.sole_hw, (1 - lam2) * Ll + mp.sole_hw)
        perp = norm(sub(r_, scale(line, lam2)))
        return min(along, mp.sole_hl - perp)
    foot = v3(ank[0]) if wl > wr else v3(ank[1])
    rf = sub(c, foot)
    rf = sub(rf, scale(v, dot(rf, v)))
    return min(mp.sole_hl, mp.sole_hw) - norm(rf)


@njit(cache=True, inline="always")
def _leg_rate(q_row, dt, p, st):
    """The legs move at most ``leg_rate`` rad/s (a jump in the skeleton or a sudden correction would throw the
    robot off its feet): all twelve leg joints scaled by one factor, so the soles stay as set together."""
    leg_idx = p.leg.idx
    f = 1.0
    if not math.isnan(st.q_prev[0, 0]) and dt > 0.0:
        big = 0.0
        for k in range(2):
            for j in range(6):
                big = max(big, abs(q_row[leg_idx[k][j]] - st.q_prev[k, j]))
        if big > p.leg_rate * dt:
            f = p.leg_rate * dt / big
    for k in range(2):
        for j in range(6):
            if f < 1.0:
                prev = st.q_prev[k, j]
                q_row[leg_idx[k][j]] = prev + f * (q_row[leg_idx[k][j]] - prev)
            st.q_prev[k, j] = q_row[leg_idx[k][j]]


# ------------------------------------------------------------------------------------------------ a frame


@njit(cache=True)
def balance_frame(q_row, t_i, h_l, h_r, face, edge, imu_r, imu_p, has_imu, com_row, anc_row, st, p, scr):
    """One frame of the balance stage: ``q_row`` (n,) balanced in place at time ``t_i``; ``h_l``, ``h_r`` the
    operator's ankle heights, ``face`` (rad) how far the operator is turned from the sensor and ``edge`` how
    near the legs are to the side of its view (the largest |x| / depth of knees and ankles), ``imu_r``,
    ``imu_p`` the measured inclination (used when ``has_imu``), ``com_row`` (3,) the COM and ``anc_row`` (4, 3)
    the hip and ankle pitch anchors (left, right) at ``q_row``, ``st`` the state record, ``p`` the settings
    (:class:`~kinemimic.balance.records.BalanceParams`), ``scr`` from :func:`scratch`. Returns (stability,
    support, V, margin, shortening, alpha, beta, gamma)."""
    drop_last = st.drop_t if not math.isnan(st.drop_t) else t_i
    dt = 0.0 if math.isnan(st.t) else max(t_i - st.t, 0.0)
    st.t = t_i

    trusted, follow = _leg_trust(face, edge, dt, p.trust, st)
    _follow_or_land(q_row, dt, follow, p, st, scr, com_row, anc_row)
    sup = _support_phase(q_row, h_l - h_r, dt, trusted, p, st)
    wl, wr = _handover(sup, dt, p.single, st)
    _level_step(q_row, wl, wr, p, scr, com_row, anc_row)
    _planted_stance(q_row, dt, wl, wr, p, st, scr, com_row, anc_row)

    c = v3(com_row)
    _feet(q_row, anc_row, p, scr)
    v0, lift_l = _swing_height(c, wl, wr, p, st, scr)
    _hold_swing_foot(t_i, drop_last, wl, wr, v0, lift_l, p.single, st, scr)

    ank = scr.ank
    v, v_double, wd = _vector_v(c, wl, wr, ank)
    stab, unstable, lam, alpha, beta, gamma = _side_fall(c, v_double, wd, p.model, ank)
    fix = unstable and not wd < 0.5
    near_left, support_pt = _nearer_foot(lam, ank)
    if fix:
        v = _correct(c, near_left, support_pt, p.model, ank)
        stab = CORRECTED
    sole_up = _imu_tilt(v, has_imu, imu_r, imu_p)

    _shorten_legs(t_i, drop_last, wl, wr, lift_l, fix, near_left, support_pt, sole_up, p.single, st, scr)
    short = _legs_at_lengths(q_row, p.leg, scr)
    _ankles(q_row, sole_up, p.leg)
    margin = _margin(c, v, wl, wr, wd, p.model, ank)
    _leg_rate(q_row, dt, p, st)
    return stab, sup, v, margin, short, alpha, beta, gamma


@njit(cache=True)
def store(outs, i, res):
    """Frame i's results ``res`` (as :func:`balance_frame` returns them) into ``outs``: stability, support (T,),
    V (T, 3), margin, shortening, alpha, beta, gamma (T,)."""
    stab, sup, v, margin, short, alpha, beta, gamma = res
    outs[0][i] = stab
    outs[1][i] = sup
    for k in range(3):
        outs[2][i, k] = v[k]
    outs[3][i] = margin
    outs[4][i] = short
    outs[5][i] = alpha
    outs[6][i] = beta
    outs[7][i] = gamma


@njit(cache=True)
def balance_frames(q, t, heights, imu, has_imu, com, anc, state, p_plain, out_stab, out_support, out_v, out_margin,
                   out_short, out_alpha, out_beta, out_gamma):  # fmt: skip
    """:func:`balance_frame` for each frame: q (T, n) balanced in place, the per-frame results into the
    ``out_`` arrays (T,) (``out_v`` (T, 3)); ``state`` an array of one state record; ``p_plain`` the
    :class:`BalanceParams` as a plain tuple."""
    p = params_from(p_plain)
    scr = scratch(p)
    st = state[0]
    outs = (out_stab, out_support, out_v, out_margin, out_short, out_alpha, out_beta, out_gamma)
    for i in range(q.shape[0]):
        face = heights[i, 2] if heights.shape[1] > 3 else 0.0
        edge = heights[i, 3] if heights.shape[1] > 3 else 0.0
        res = balance_frame(q[i], t[i], heights[i, 0], heights[i, 1], face, edge, imu[i, 0], imu[i, 1], has_imu,
                            com[i], anc[i], st, p, scr)  # fmt: skip
        store(outs, i, res)
