"""The balance stage's per-frame mathematics (paper §5), compiled with numba: the same steps as
:meth:`kinemimic.balance.Balancer.run` documents, as scalar code for one frame (:func:`balance_frame`, which
the fused pipeline kernel calls) and a loop over frames (:func:`balance_frames`), with the support phase, the
handover weights, the support legs' drops and the last leg command carried in a state vector between calls.
Vectors are tuples (:mod:`kinemimic.vec`): a frame allocates nothing.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from kinemimic.retarget.kernel import ankles_t, leg_solve_t
from kinemimic.robot.fk_kernel import fk_pose, fk_scratch
from kinemimic.vec import add, angle, axpy, cross, dot, norm, reject, scale, sub, unit, v3
from kinemimic.vec import rotate as vrot

# state vector layout: the support phase, the handover weights (left, right), the last frame's time, the
# support detection's baseline, wanted phase and pending time, the support legs' drops and when they were last
# updated, then the last commanded leg joints (left leg's six, right leg's six; NaN before the first frame), then
# the planted stance: the left ankle from the right one across the ground plane (two coordinates) and the feet's
# relative yaw (NaN: none yet), then how far the operator's legs are trusted (NaN: not yet) and the legs'
# joints last followed from them (left six, right six), then whether a high swing foot is being brought down
# (1), whether it has been (1, until back on both feet), the swing foot's height last frame, and whether the
# legs are still catching up with the imitation after a landing (1; for each flag 0 or NaN: no), then how much of
# that height the swing leg could not take back by straightening, and the support leg's shortening for the held
# swing foot (for the left foot held, for the right)
S_SUPPORT, S_WL, S_WR, S_T, S_BASE, S_WANT, S_PEND, S_DROP_L, S_DROP_R, S_DROP_T = range(10)
S_QPREV = 10
S_STANCE = 22
S_TRUST = 25
S_HELD = 26
S_LAND = 38
S_LANDED = 39
S_LIFT = 40
S_CATCH = 41
S_REACH = 42
S_KEEP = 43
STATE_SIZE = 45
DOUBLE, LEFT, RIGHT = 0, 1, 2
STABLE, LIMIT, CORRECTED = 0, 1, 2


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


#: the order of the balance settings tuple :func:`balance_frame` takes (built by ``Balancer``)
PARAMS = (
    "leg_idx", "leg_w", "leg_lo", "leg_hi", "leg_t0", "leg_s0", "leg_n0", "leg_L", "single_on", "single_off",
    "debounce", "baseline_tau", "handover", "release_at", "max_drop", "drop_fade", "inset_m", "ball_radius",
    "center_com", "sole_hl", "sole_hw", "single_max_flex", "leg_rate", "max_step", "standing", "fk", "anc_ids",
    "stance_rate", "stance_yaw_rate", "feet_gap", "trust", "support_yaw_rate", "land",
    "swing_clearance", "single_max_crouch", "bounded_crouch",
)  # fmt: skip
# where the helpers below find their settings in that tuple
_LEG_L, _CENTER_COM, _SOLE_HW, _FK, _ANC_IDS, _STANCE_RATE, _STANCE_YAW_RATE, _FEET_GAP = (
    PARAMS.index(k) for k in ("leg_L", "center_com", "sole_hw", "fk", "anc_ids", "stance_rate", "stance_yaw_rate",
                              "feet_gap")
)  # fmt: skip


@njit(cache=True)
def scratch(bp):
    """Per-call scratch for :func:`balance_frame` (settings ``bp``): the feet ``ank``, hips ``hip``, hip→heel
    directions ``dhat`` (2, 3), the legs' lengths now ``D`` and before ``D0`` (2,), their full lengths ``Lk``
    (2,), and the forward kinematics' ``qpos``, ``xpos``, ``xmat``, ``anchor``."""
    leg_L, fk = bp[_LEG_L], bp[_FK]
    Lk = np.empty(2)
    for k in range(2):
        Lk[k] = leg_L[k, 0] + leg_L[k, 1]
    xpos, xmat, anchor = fk_scratch(fk[0].shape[0], fk[7].shape[0])
    qpos = fk[11].copy()
    return np.empty((2, 3)), np.empty((2, 3)), np.empty((2, 3)), np.empty(2), np.empty(2), Lk, qpos, xpos, xmat, anchor


@njit(cache=True)
def _fk(q_row, bp, scr, com_row, anc_row):
    """The COM and the anchors of pose ``q_row`` by forward kinematics, into ``com_row`` and ``anc_row``."""
    fk_pose(q_row, bp[_FK], bp[_ANC_IDS], scr[6], scr[7], scr[8], scr[9], com_row, anc_row)


@njit(cache=True)
def _solve_leg(q_row, k, d, frac, turn, bp):
    """Leg ``k`` of ``q_row`` solved in closed form (§4.3) for the hip→heel direction ``d`` at ``frac`` of its
    length, in its present leg plane (hip yaw and roll); its hip pitch and knee set within their limits, and
    with ``turn`` the yaw and roll too, for a plane turned to contain a new ``d``."""
    leg_idx, leg_w, leg_lo, leg_hi, leg_t0, leg_s0, leg_n0, leg_L = bp[:8]
    idx = leg_idx[k]
    n = vrot(leg_w[k, 0], q_row[idx[0]], vrot(leg_w[k, 1], q_row[idx[1]], leg_n0[k]))
    if turn:
        n = unit(reject(n, d))
    y, r, pitch, knee = leg_solve_t(leg_w[k], leg_lo[k], leg_hi[k], leg_t0[k], leg_s0[k], leg_n0[k], leg_L[k, 0],
                                    leg_L[k, 1], d, n, frac)  # fmt: skip
    if turn:
        q_row[idx[0]] = min(max(y, leg_lo[k, 0]), leg_hi[k, 0])
        q_row[idx[1]] = min(max(r, leg_lo[k, 1]), leg_hi[k, 1])
    q_row[idx[2]] = min(max(pitch, leg_lo[k, 2]), leg_hi[k, 2])
    q_row[idx[3]] = min(max(knee, leg_lo[k, 3]), leg_hi[k, 3])


@njit(cache=True)
def _plant_yaw(q_row, dt, released, st, bp):
    """Hold the feet's relative yaw (the hip yaws' difference, signed by their axes) to at most
    ``stance_yaw_rate`` rad/s of change unless the swing foot is ``released``; the held-back part is taken off
    both hip yaws, half each (the pelvis turns over the planted feet instead). Returns True when the legs
    changed."""
    leg_idx, leg_w, leg_lo, leg_hi, yaw_rate = bp[0], bp[1], bp[2], bp[3], bp[_STANCE_YAW_RATE]
    il, ir = leg_idx[0][0], leg_idx[1][0]
    sl = 1.0 if leg_w[0, 0, 2] >= 0 else -1.0
    sr = 1.0 if leg_w[1, 0, 2] >= 0 else -1.0
    psi = sl * q_row[il] - sr * q_row[ir]
    if released or math.isnan(st[S_STANCE + 2]):
        st[S_STANCE + 2] = psi
        return False
    lim = yaw_rate * dt
    d = psi - st[S_STANCE + 2]
    kept = min(max(d, -lim), lim)
    st[S_STANCE + 2] += kept
    back = d - kept
    if abs(back) < 1e-4:
        return False
    # half each; what one hip's limit refuses, the other takes
    psi_new = st[S_STANCE + 2]
    q_row[il] = min(max(q_row[il] - sl * 0.5 * back, leg_lo[0, 0]), leg_hi[0, 0])
    q_row[ir] = min(max(sr * (sl * q_row[il] - psi_new), leg_lo[1, 0]), leg_hi[1, 0])
    q_row[il] = min(max(sl * (psi_new + sr * q_row[ir]), leg_lo[0, 0]), leg_hi[0, 0])
    return True


@njit(cache=True)
def _plant(q_row, dt, released, com_row, anc_row, st, bp):
    """Hold the stance: the left ankle's place from the right one across the ground plane (normal: from the
    feet's midpoint to the COM; axes: the feet's mean heading) moves at most ``stance_rate`` m/s toward the
    imitated one, and never brings the soles closer side by side than their widths and ``feet_gap``, unless
    the swing foot is ``released``. What is held back moves both ankles by half each, in opposite directions,
    and both legs are solved again in closed form for their new hip→ankle lines (§4.3). Returns True when the
    legs changed."""
    leg_idx, leg_w, leg_L = bp[0], bp[1], bp[_LEG_L]
    stance_rate, center_com = bp[_STANCE_RATE], bp[_CENTER_COM]
    a_l = v3(anc_row[1])
    a_r = v3(anc_row[3])
    g = unit(sub(v3(com_row), scale(add(a_l, a_r), 0.5))) if center_com else (0.0, 0.0, 1.0)
    heading = add(vrot(leg_w[0, 0], q_row[leg_idx[0][0]], (1.0, 0.0, 0.0)),
                  vrot(leg_w[1, 0], q_row[leg_idx[1][0]], (1.0, 0.0, 0.0)))  # fmt: skip
    e1 = unit(reject(heading, g))
    e2 = cross(g, e1)
    s = sub(a_l, a_r)
    s1, s2 = dot(s, e1), dot(s, e2)
    if released or math.isnan(st[S_STANCE]):
        st[S_STANCE] = s1
        st[S_STANCE + 1] = s2
        if released:
            return False
    d1, d2 = s1 - st[S_STANCE], s2 - st[S_STANCE + 1]
    step = math.sqrt(d1 * d1 + d2 * d2)
    lim = stance_rate * dt
    f = lim / step if step > lim else 1.0
    st[S_STANCE] += f * d1
    # the soles never closer side by side than their widths and ``feet_gap`` (feet that touch or cross stand
    # on a support too narrow to balance over, and collide)
    st[S_STANCE + 1] = max(st[S_STANCE + 1] + f * d2, 2.0 * bp[_SOLE_HW] + bp[_FEET_GAP])
    b1, b2 = s1 - st[S_STANCE], s2 - st[S_STANCE + 1]
    if b1 * b1 + b2 * b2 < 1e-8:
        return False
    # the part of the imitated placement that is held back, half on each ankle
    back = scale(add(scale(e1, b1), scale(e2, b2)), 0.5)
    for k in range(2):
        hip = v3(anc_row[2 * k])
        ank = sub(v3(anc_row[2 * k + 1]), back) if k == 0 else add(v3(anc_row[2 * k + 1]), back)
        dv = sub(ank, hip)
        dh = unit(dv)
        Lk = leg_L[k, 0] + leg_L[k, 1]
        _solve_leg(q_row, k, dh, min(norm(dv) / Lk, 1.0), True, bp)
    return True


@njit(cache=True)
def balance_frame(q_row, t_i, h_l, h_r, face, edge, imu_r, imu_p, has_imu, com_row, anc_row, st, bp, scr):
    """One frame of the balance stage: ``q_row`` (n,) balanced in place at time ``t_i``; ``h_l``, ``h_r`` the
    operator's ankle heights, ``face`` (rad) how far the operator is turned from the sensor and ``edge`` how
    near the legs are to the side of its view (the largest |x| / depth of knees and ankles), ``imu_r``,
    ``imu_p`` the measured inclination (used when ``has_imu``), ``com_row`` (3,) the COM and ``anc_row`` (4, 3)
    the hip and ankle pitch anchors (left, right) at ``q_row``, ``st`` the state vector, ``bp`` the settings
    (:data:`PARAMS`), ``scr`` from :func:`scratch`. Returns (stability, support, V, margin, shortening, alpha,
    beta, gamma)."""
    (leg_idx, leg_w, leg_lo, leg_hi, leg_t0, leg_s0, leg_n0, leg_L, single_on, single_off, debounce,
     baseline_tau, handover, release_at, max_drop, drop_fade, inset_m, ball_radius, center_com, sole_hl, sole_hw,
     single_max_flex, leg_rate, max_step, standing, fk, anc_ids, stance_rate, _, _,
     trust_p, support_yaw_rate, land_p, swing_clear, single_max_crouch, bounded) = bp  # fmt: skip
    ank, hip, dhat, D, D0, Lk = scr[0], scr[1], scr[2], scr[3], scr[4], scr[5]
    drop_last = st[S_DROP_T] if not math.isnan(st[S_DROP_T]) else t_i
    # ---- support phase (the operator's feet heights, baseline, debounce, hysteresis, handover)
    dt = 0.0 if math.isnan(st[S_T]) else max(t_i - st[S_T], 0.0)
    st[S_T] = t_i

    # ---- the operator's legs, trusted or not: a body turned from the sensor hides one leg behind the other
    # and one near the side of the view loses its legs, and the sensor then reports legs that jump about;
    # as the trust falls (fast) the robot's legs follow the imitation ever more slowly and stop, until it
    # returns (slowly); no single support starts without it
    trusted = 1.0
    trust_on, face_lo, face_hi, edge_lo, edge_hi, trust_fall, trust_rise, follow_hz = trust_p
    land_lift, land_hz, land_done, land_catch_hz, land_reach = land_p
    follow = 1.0
    if trust_on > 0.0:
        raw = min(1.0 - _smooth01((face - face_lo) / (face_hi - face_lo)),
                  1.0 - _smooth01((edge - edge_lo) / (edge_hi - edge_lo)))  # fmt: skip
        if math.isnan(st[S_TRUST]):
            st[S_TRUST] = raw
        st[S_TRUST] += min(max(raw - st[S_TRUST], -trust_fall * dt), trust_rise * dt)
        trusted = st[S_TRUST]
        follow = 1.0 if trusted >= 1.0 else min(trusted * trusted * follow_hz * dt, 1.0)
    # ---- landing: a swing foot lifted high comes down, still on one foot, with both legs going to the standing
    # pose (the support leg straight, the pelvis level), before the weight returns to both feet; the legs then
    # catch up with the imitation at ``land_catch_hz``
    landing = land_lift > 0.0 and st[S_LAND] > 0.0
    catching = land_catch_hz > 0.0 and st[S_CATCH] > 0.0 and not landing
    if trust_on > 0.0 or land_lift > 0.0:
        f_land = min(land_hz * dt, 1.0)
        f_k = min(follow, land_catch_hz * dt) if catching else follow
        gap = 0.0
        for k in range(2):
            for j in range(6):
                jj = leg_idx[k][j]
                h = st[S_HELD + 6 * k + j]
                if landing:
                    h = standing[jj] if math.isnan(h) else h + f_land * (standing[jj] - h)
                    gap = max(gap, abs(standing[jj] - h))
                else:
                    h = q_row[jj] if (f_k >= 1.0 or math.isnan(h)) else h + f_k * (q_row[jj] - h)
                    gap = max(gap, abs(q_row[jj] - h))
                st[S_HELD + 6 * k + j] = h
                q_row[jj] = h
        if landing or f_k < 1.0:
            _fk(q_row, bp, scr, com_row, anc_row)
        low = st[S_LIFT] < land_lift and not (land_reach > 0.0 and st[S_REACH] > land_reach)
        if landing and (low or gap < land_done):
            # the swing foot is low (or the legs stand): the weight returns to both feet as usual, and the legs
            # catch up with the imitation for at most a second
            st[S_LAND] = 0.0
            st[S_LANDED] = 1.0
            st[S_CATCH] = 1.0
        elif catching:
            st[S_CATCH] = 0.0 if gap < land_done else st[S_CATCH] - dt
    dh = h_l - h_r
    if math.isnan(st[S_BASE]):
        st[S_BASE] = min(max(dh, -single_off), single_off)
    d = dh - st[S_BASE]
    sup = int(st[S_SUPPORT])
    wl_now, wr_now = st[S_WL], st[S_WR]
    if sup == DOUBLE:
        if abs(d) < single_off:
            st[S_BASE] += min(dt / baseline_tau, 1.0) * d
        want = RIGHT if d > single_on else (LEFT if d < -single_on else DOUBLE)
        # a bend, a crouch or a lunge (the support leg's hip or knee flexed) is no stance to stand on one leg from
        if want != DOUBLE and _flexion(q_row, leg_idx, leg_lo, leg_hi, 0 if want == LEFT else 1) > single_max_flex:
            want = DOUBLE
        # nor is a robot already crouched on that leg (its last command; the legs' levelling in double support
        # bends it): the handover crouches it further, and it was let go on a knee bent 65-70°
        if want != DOUBLE and abs(st[S_QPREV + (0 if want == LEFT else 6) + 3]) > single_max_crouch:
            want = DOUBLE
        if trusted < 0.9:
            want = DOUBLE
        if want != DOUBLE and want == int(st[S_WANT]):
            st[S_PEND] += dt
        else:
            st[S_PEND] = 0.0
        st[S_WANT] = want
        if want != DOUBLE and st[S_PEND] >= debounce:
            sup = want
    elif st[S_LAND] > 0.0:
        pass
    elif (
        (sup == RIGHT and d < single_off)
        or (sup == LEFT and d > -single_off)
        # a squat or a deep bend on the support leg: back onto both feet (Kinect's ankles part when the
        # operator bends down, and a robot crouched on one leg topples)
        or _flexion(q_row, leg_idx, leg_lo, leg_hi, 0 if sup == LEFT else 1) > 2.0 * single_max_flex
        or trusted < 0.5
        or st[S_LANDED] > 0.0
    ):
        high = st[S_LIFT] > land_lift or (land_reach > 0.0 and st[S_REACH] > land_reach)
        if land_lift > 0.0 and not st[S_LANDED] > 0.0 and high and max(wl_now, wr_now) >= 1.0:
            # the swing foot is high: it comes down first (above), still on one foot
            st[S_LAND] = 1.0
        else:
            # back on both feet: the next lift must again be held ``debounce`` before single support
            sup = DOUBLE
            st[S_WANT] = DOUBLE
            st[S_PEND] = 0.0
            st[S_LANDED] = 0.0
    st[S_SUPPORT] = sup
    rate = dt / max(handover, 1e-6)
    tl = 1.0 if sup == LEFT else 0.0
    tr = 1.0 if sup == RIGHT else 0.0
    st[S_WL] += min(max(tl - st[S_WL], -rate), rate)
    st[S_WR] += min(max(tr - st[S_WR], -rate), rate)
    wl = st[S_WL]
    wr = st[S_WR]

    # ---- a step the legs could not level in double support (a lunge, a deep uneven bend): both legs taken
    # toward the standing pose, in one step, until the feet differ by ``max_step`` along the COM's direction
    if wl == 0.0 and wr == 0.0 and max_step > 0.0:
        c0 = v3(com_row)
        mid = scale(add(anc_row[1], anc_row[3]), 0.5)
        up0 = unit(sub(c0, mid)) if center_com else (0.0, 0.0, 1.0)
        step_h = abs(dot(sub(anc_row[1], anc_row[3]), up0))
        if step_h > max_step:
            f_s = max_step / step_h
            for k in range(2):
                for j in range(6):
                    jj = leg_idx[k][j]
                    q_row[jj] = standing[jj] + f_s * (q_row[jj] - standing[jj])
            _fk(q_row, bp, scr, com_row, anc_row)

    # ---- the planted stance: while both feet bear weight they cannot move against each other across the
    # ground (friction holds them; pushing them apart tips the robot), so the ankles' placement relative to
    # each other follows the imitation at most ``stance_rate`` m/s; a released swing foot moves freely
    if stance_rate > 0.0:
        released = max(wl, wr) >= release_at
        y_l, y_r = q_row[leg_idx[0][0]], q_row[leg_idx[1][0]]
        yawed = _plant_yaw(q_row, dt, released, st, bp)
        if yawed:
            # the ankles turned with the hip yaws (about the yaw axis through the hip: near enough for the
            # placement below; the forward kinematics after it is exact)
            for k in range(2):
                dy = q_row[leg_idx[k][0]] - (y_l if k == 0 else y_r)
                h_k = v3(anc_row[2 * k])
                _set(anc_row, 2 * k + 1, add(h_k, vrot(leg_w[k, 0], dy, sub(v3(anc_row[2 * k + 1]), h_k))))
        if _plant(q_row, dt, released, com_row, anc_row, st, bp) or yawed:
            _fk(q_row, bp, scr, com_row, anc_row)
        if released and support_yaw_rate > 0.0 and not math.isnan(st[S_QPREV]):
            # on one foot, the body turns over it at most ``support_yaw_rate`` (a planted foot as well)
            ks = 0 if wl > wr else 1
            jy = leg_idx[ks][0]
            prev = st[S_QPREV + 6 * ks]
            lim = support_yaw_rate * dt
            y = min(max(q_row[jy], prev - lim), prev + lim)
            if y != q_row[jy]:
                q_row[jy] = y
                _fk(q_row, bp, scr, com_row, anc_row)

    # ---- the feet, their legs' lengths
    c = v3(com_row)
    for k in range(2):
        for j in range(3):
            hip[k, j] = anc_row[2 * k, j]
            ank[k, j] = anc_row[2 * k + 1, j]
        dv = sub(ank[k], hip[k])
        D0[k] = norm(dv)
        D[k] = D0[k]
        _set(dhat, k, (dv[0] / D0[k], dv[1] / D0[k], dv[2] / D0[k]))
    a_l0 = v3(ank[0])
    a_r0 = v3(ank[1])
    w_single = max(wl, wr)
    if center_com:
        v0 = unit(sub(c, scale(add(a_l0, a_r0), 0.5)))
    else:
        v0 = (0.0, 0.0, 1.0)
    lift_l = dot(sub(a_l0, a_r0), v0)
    st[S_LIFT] = 0.0
    st[S_REACH] = 0.0
    if w_single > 0.0:
        # the swing foot's height above the support sole, along the direction from that foot to the COM (the
        # V the ankles turn to on one foot)
        u_s = unit(sub(c, a_l0 if wl > wr else a_r0))
        h_s = dot(sub(a_l0, a_r0), u_s)
        st[S_LIFT] = h_s if wr > wl else -h_s
        # and how much of that height its leg cannot take back by straightening along its line (a straight leg
        # swung forward or out): that much would have to come off the support leg
        ksw = 0 if wr > wl else 1
        st[S_REACH] = st[S_LIFT] - (Lk[ksw] - D0[ksw]) * max(-dot(dhat[ksw], u_s), 0.0)
    rel = release_at
    for k in range(2):
        o = 1 - k
        lift = lift_l if k == 0 else -lift_l
        w_other = wr if k == 0 else wl
        keep = lift * (1.0 - _smooth01((w_other - rel) / (1.0 - rel))) if lift > 0 else 0.0
        cos_k = max(-dot(dhat[k], v0), 0.2)
        want_d = D[k] + keep / cos_k
        spare = max(want_d - Lk[k], 0.0)
        D[k] = min(max(want_d, 0.05 * Lk[k]), Lk[k])
        _set(ank, k, axpy(hip[k], D[k], dhat[k]))
        cos_o = max(-dot(dhat[o], v0), 0.2)
        # the other leg's shortening for it; ``bounded``: at most ``max_drop`` (with the drop below), and once the
        # swing foot is released it fades at half ``drop_fade`` (the held foot rises to its lift within a few
        # frames, and a support leg straightened as fast on one foot threw the robot)
        short_o = spare * cos_k
        if bounded:
            short_o = min(short_o, max_drop)
            prev_keep = st[S_KEEP + k] if not math.isnan(st[S_KEEP + k]) else 0.0
            if w_single >= rel and w_other > (wl if k == 0 else wr):
                short_o = max(short_o, prev_keep - 0.5 * drop_fade * max(t_i - drop_last, 0.0))
        st[S_KEEP + k] = short_o if bounded else 0.0
        D[o] = min(max(D[o] - short_o / cos_o, 0.05 * Lk[o]), Lk[o])
        _set(ank, o, axpy(hip[o], D[o], dhat[o]))

    # ---- V (eq. 3), single-leg V, the side-fall test (eq. 4-6)
    line = sub(ank[1], ank[0])
    v_double = unit(cross(line, cross(sub(c, ank[0]), line)))
    v_left = unit(sub(c, ank[0]))
    v_right = unit(sub(c, ank[1]))
    wd = 1.0 - wl - wr
    v = unit(add(add(scale(v_double, wd), scale(v_left, wl)), scale(v_right, wr)))
    alpha = angle(sub(c, ank[1]), v_double)
    beta = angle(sub(c, ank[0]), v_double)
    gamma = angle(sub(c, ank[1]), sub(c, ank[0]))
    h = max(norm(sub(c, scale(add(ank[0], ank[1]), 0.5))), 1e-6)
    tol = math.asin(min(max(ball_radius / h, 0.0), 1.0))
    excess = alpha + beta - gamma
    lam = dot(sub(c, ank[0]), line) / max(dot(line, line), 1e-12)
    stab = STABLE
    if min(alpha, beta) < tol and excess < 2 * tol:
        stab = LIMIT
    unstable = excess >= 2 * tol and (lam < 0 or lam > 1)
    single = wd < 0.5
    if single and stab == LIMIT:
        stab = STABLE
    fix = unstable and not single
    near_left = lam < 0.5
    support_pt = v3(ank[0]) if near_left else v3(ank[1])
    inward = unit(line if near_left else scale(line, -1.0))
    inset = min(inset_m, 0.25 * norm(line))
    if fix:
        v = unit(sub(c, axpy(support_pt, inset, inward)))
        stab = CORRECTED

    # ---- IMU (§5.4), the feet against the ground plane, the support leg's drop (held, then faded)
    sole_up = v
    if has_imu:
        sole_up = vrot((0.0, 1.0, 0.0), imu_p, vrot((1.0, 0.0, 0.0), imu_r, v))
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
        target = max(lift, swing_clear) * _smooth01((w_other - rel) / (1.0 - rel))
        if active:
            delta_h = target - height
        else:
            delta_h = -height if height < 0 else 0.0
        cos_k = max(-dot(dhat[k], sole_up), 0.2)
        want_d = D[k] - delta_h / cos_k
        spare = max(want_d - Lk[k], 0.0) * cos_k
        D[k] = min(max(want_d, 0.05 * Lk[k]), Lk[k])
        _set(ank, k, axpy(hip[k], D[k], dhat[k]))
        cos_o = max(-dot(dhat[o], sole_up), 0.2)
        pre_release = active and (w_other < rel) and not fix
        # what the first pass already took off the other leg for this one (written above, this frame)
        need = min(spare, max(max_drop - st[S_KEEP + k], 0.0)) if pre_release else 0.0
        sd = S_DROP_L if k == 0 else S_DROP_R
        fade = 0.5 * drop_fade if bounded and w_single >= rel else drop_fade
        st[sd] = max(need, st[sd] - fade * max(t_i - drop_last, 0.0))
        D[o] = min(max(D[o] - st[sd] / cos_o, 0.05 * Lk[o]), Lk[o])
        _set(ank, o, axpy(hip[o], D[o], dhat[o]))
        if st[sd] > need and (active or w_single < rel):
            # the drop fading out is more than the swing foot needs (or, back on both feet, needed at all): it
            # would push this foot below the other's sole (the robot then stands on it alone, the model's COM
            # between the feet), so this leg is shortened by the excess and the feet stay level
            below = (target if active else 0.0) - dot(sub(ank[k], ank[o]), sole_up)
            if below > 0.0:
                D[k] = min(max(D[k] - below / cos_k, 0.05 * Lk[k]), Lk[k])
                _set(ank, k, axpy(hip[k], D[k], dhat[k]))
    st[S_DROP_T] = t_i

    # ---- the legs at their new lengths (§4.3), then the ankles so each sole is normal to V (§5.2)
    short = 0.0
    for k in range(2):
        short = max(short, abs(D[k] - D0[k]))
        if abs(D[k] - D0[k]) > 1e-6:
            # within the limits now, so the ankles below are set for the pose the servos will take
            _solve_leg(q_row, k, v3(dhat[k]), D[k] / Lk[k], False, bp)
    for k in range(2):
        idx = leg_idx[k]
        w, lo, hi = leg_w[k], leg_lo[k], leg_hi[k]
        a0, a1 = ankles_t(w, lo, hi, q_row[idx[0]], q_row[idx[1]], q_row[idx[2]], q_row[idx[3]], sole_up)
        exc = max(a0 - hi[4], 0.0) + min(a0 - lo[4], 0.0)
        if exc != 0.0:
            sgn = 1.0 if dot(w[4], w[2]) >= 0 else -1.0
            q_row[idx[2]] = min(max(q_row[idx[2]] + sgn * exc, lo[2]), hi[2])
            a0, a1 = ankles_t(w, lo, hi, q_row[idx[0]], q_row[idx[1]], q_row[idx[2]], q_row[idx[3]], sole_up)
        q_row[idx[4]] = a0
        q_row[idx[5]] = a1

    # ---- the model's margin: the COM's projection along V against the feet
    line = sub(ank[1], ank[0])
    Lsq = max(dot(line, line), 1e-12)
    r_ = sub(c, ank[0])
    r_ = sub(r_, scale(v, dot(r_, v)))
    lam2 = dot(r_, line) / Lsq
    Ll = math.sqrt(Lsq)
    if wd >= 0.5:
        along = min(lam2 * Ll + sole_hw, (1 - lam2) * Ll + sole_hw)
        perp = norm(sub(r_, scale(line, lam2)))
        margin = min(along, sole_hl - perp)
    else:
        foot = v3(ank[0]) if wl > wr else v3(ank[1])
        rf = sub(c, foot)
        rf = sub(rf, scale(v, dot(rf, v)))
        margin = min(sole_hl, sole_hw) - norm(rf)

    # ---- the legs move at most ``leg_rate`` rad/s (a jump in the skeleton or a sudden correction would throw
    # the robot off its feet): all twelve leg joints scaled by one factor, so the soles stay as set together
    f = 1.0
    if not math.isnan(st[S_QPREV]) and dt > 0.0:
        big = 0.0
        for k in range(2):
            for j in range(6):
                big = max(big, abs(q_row[leg_idx[k][j]] - st[S_QPREV + 6 * k + j]))
        if big > leg_rate * dt:
            f = leg_rate * dt / big
    for k in range(2):
        for j in range(6):
            if f < 1.0:
                prev = st[S_QPREV + 6 * k + j]
                q_row[leg_idx[k][j]] = prev + f * (q_row[leg_idx[k][j]] - prev)
            st[S_QPREV + 6 * k + j] = q_row[leg_idx[k][j]]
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
def balance_frames(q, t, heights, imu, has_imu, com, anc, st, bp, out_stab, out_support, out_v, out_margin,
                   out_short, out_alpha, out_beta, out_gamma):  # fmt: skip
    """:func:`balance_frame` for each frame: q (T, n) balanced in place, the per-frame results into the
    ``out_`` arrays (T,) (``out_v`` (T, 3))."""
    scr = scratch(bp)
    outs = (out_stab, out_support, out_v, out_margin, out_short, out_alpha, out_beta, out_gamma)
    for i in range(q.shape[0]):
        face = heights[i, 2] if heights.shape[1] > 3 else 0.0
        edge = heights[i, 3] if heights.shape[1] > 3 else 0.0
        res = balance_frame(q[i], t[i], heights[i, 0], heights[i, 1], face, edge, imu[i, 0], imu[i, 1], has_imu,
                            com[i], anc[i], st, bp, scr)  # fmt: skip
        store(outs, i, res)
