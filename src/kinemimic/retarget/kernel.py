"""The closed-form retargeting compiled with numba: one frame's chain sections as scalar code
(:func:`retarget_frame`: its stateless part, then each arm's branch), looped over the frames of a sequence
(batch) or run on one frame (streaming). Same mathematics as :mod:`solver`'s documentation describes;
:class:`~kinemimic.retarget.solver.Retargeter` packs the robot's rest geometry into a tuple of arrays
(:class:`RetargetParams`) and calls :func:`solve_frames`.

Vectors are tuples (:mod:`kinemimic.vec`), so a frame allocates nothing.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from kinemimic._jit import njit
from kinemimic.vec import add, angle, axpy, cross, dot, norm, reject, rot_cs, scale, sub, unit, v3
from kinemimic.vec import rotate as vrot


class LegGeometry(NamedTuple):
    """Both legs' rest geometry as the compiled code reads it, left then right: joint indices ``idx`` (2, 6)
    in the pose (hip yaw, roll, pitch, knee, ankle pitch, ankle roll), rest axes ``w`` (2, 6, 3), limits
    ``lo``/``hi`` (2, 6) rad, the leg plane's rest frame ``t0``, ``s0``, ``n0`` (2, 3) and the thigh and shank
    lengths ``L`` (2, 2) m."""

    idx: NDArray[np.int64]
    w: NDArray[np.float64]
    lo: NDArray[np.float64]
    hi: NDArray[np.float64]
    t0: NDArray[np.float64]
    s0: NDArray[np.float64]
    n0: NDArray[np.float64]
    L: NDArray[np.float64]


# Kinect joint indices
HC, SP, SC, HEAD = 0, 1, 2, 3
SL, EL, WL = 4, 5, 6
SR, ER, WR = 8, 9, 10
HL, KL, AL = 12, 13, 14
HR, KR, AR = 16, 17, 18

_SING_LO, _SING_HI = math.sin(math.radians(6.0)), math.sin(math.radians(25.0))
_BEND_LO, _BEND_HI = math.sin(math.radians(8.0)), math.sin(math.radians(30.0))
_PLANE_MARGIN = math.radians(2.0)
_STRAIGHT_LO, _STRAIGHT_HI = math.sin(math.radians(4.0)), math.sin(math.radians(15.0))


# ------------------------------------------------------------------------------------------- subproblems


@njit(cache=True)
def sp1(w, p, q):
    """Angle about unit axis w taking p to q, both projected on the plane normal to w."""
    pp = reject(p, w)
    qq = reject(q, w)
    return math.atan2(dot(w, cross(pp, qq)), dot(pp, qq))


@njit(cache=True)
def sp2(w1, w2, p, q):
    """Both solutions of rot(w1, t1) rot(w2, t2) p = q: (t1, t2) of the + root, then of the - root."""
    a = dot(w1, w2)
    w12 = cross(w1, w2)
    den = a * a - 1.0
    w2p = dot(w2, p)
    w1q = dot(w1, q)
    alpha = (a * w2p - w1q) / den
    beta = (a * w1q - w2p) / den
    g2 = (dot(p, p) - alpha * alpha - beta * beta - 2 * alpha * beta * a) / max(dot(w12, w12), 1e-12)
    gamma = math.sqrt(max(g2, 0.0))
    base = axpy(scale(w1, alpha), beta, w2)
    c0 = axpy(base, gamma, w12)
    c1 = axpy(base, -gamma, w12)
    return (sp1(w1, c0, q), sp1(w2, p, c0), sp1(w1, c1, q), sp1(w2, p, c1))


@njit(cache=True, inline="always")
def _wrap(theta, lo, hi):
    mid = 0.5 * (lo + hi)
    return theta - 2 * math.pi * round((theta - mid) / (2 * math.pi))


@njit(cache=True, inline="always")
def _viol(theta, lo, hi):
    return max(lo - theta, 0.0) + max(theta - hi, 0.0)


@njit(cache=True, inline="always")
def _smooth(x, lo, hi):
    t = min(max((x - lo) / (hi - lo), 0.0), 1.0)
    return t * t * (3.0 - 2.0 * t)


@njit(cache=True, inline="always")
def _angwrap(x):
    return math.atan2(math.sin(x), math.cos(x))


@njit(cache=True)
def pick2(c, lo0, hi0, lo1, hi1):
    """Of two (a, b) candidates ``c`` = (a0, b0, a1, b1), the feasible one with the smaller |a| + |b| (wrapped
    into range)."""
    oa = _wrap(c[0], lo0, hi0)
    ob = _wrap(c[1], lo1, hi1)
    best = 1e300
    for k in range(2):
        a = _wrap(c[2 * k], lo0, hi0)
        b = _wrap(c[2 * k + 1], lo1, hi1)
        score = (_viol(a, lo0, hi0) + _viol(b, lo1, hi1)) * 100.0 + abs(a) + abs(b)
        if score < best:
            best = score
            oa = a
            ob = b
    return oa, ob


# ----------------------------------------------------------------------------------------------------- legs


@njit(cache=True)
def leg_solve_t(w, lo, hi, t0, s0, n0, L1, L2, d, n, frac):
    """Hip yaw, roll, pitch and knee from the hip→heel direction d, leg-plane normal n and length fraction
    frac, for one leg whose rest axes are w (6, 3)."""
    D = min(max(frac * (L1 + L2), abs(L1 - L2) + 1e-6), (L1 + L2) * (1 - 1e-9))
    cb = min(max((L1 * L1 + D * D - L2 * L2) / (2 * L1 * D), -1.0), 1.0)
    thigh = rot_cs(n, cb, -math.sqrt(max(1.0 - cb * cb, 0.0)), d)
    shank = unit(sub(scale(d, D), scale(thigh, L1)))
    w0 = v3(w[0])
    w1 = v3(w[1])
    w2 = v3(w[2])
    y, r = pick2(sp2(w0, w1, n0, n), lo[0], hi[0], lo[1], hi[1])
    cy, sy = math.cos(y), math.sin(y)
    cr, sr = math.cos(r), math.sin(r)
    tl = rot_cs(w1, cr, -sr, rot_cs(w0, cy, -sy, thigh))
    pitch = _wrap(sp1(w2, t0, tl), lo[2], hi[2])
    sl = vrot(w2, -pitch, rot_cs(w1, cr, -sr, rot_cs(w0, cy, -sy, shank)))
    knee = sp1(w[3], s0, sl)
    return y, r, pitch, _wrap(knee, lo[3], hi[3])


@njit(cache=True)
def ankles_t(w, lo, hi, yaw, roll, pitch, knee, up):
    """Ankle (pitch, roll) making the sole's normal (rest: +z) point along ``up`` given the hip's yaw, roll,
    pitch and the knee."""
    v = unit(up)
    v = vrot(w[0], -yaw, v)
    v = vrot(w[1], -roll, v)
    v = vrot(w[2], -pitch, v)
    v = vrot(w[3], -knee, v)
    return pick2(sp2(v3(w[4]), v3(w[5]), (0.0, 0.0, 1.0), v), lo[4], hi[4], lo[5], hi[5])


@njit(cache=True)
def leg_features(hip, knee, ankle, L1, L2):
    """The paper's leg representation in the hip frame, for a robot leg of thigh and shank lengths L1, L2: the
    hip–heel distance as a fraction of the leg's length, the unit hip→heel direction d and the leg-plane
    normal n. The hip→heel line is the robot's own (L1 along the operator's thigh, then L2 along the shank),
    so the law of cosines gives back the operator's segment directions whatever the leg proportions."""
    tu = unit(sub(knee, hip))
    cu = unit(sub(ankle, knee))
    dv = axpy(scale(tu, L1), L2, cu)
    d = unit(dv)
    s = min(max(norm(dv) / max(L1 + L2, 1e-9), 0.0), 1.0)
    lat = unit(reject((0.0, 1.0, 0.0), d))
    n_raw = cross(tu, cu)
    bend = norm(n_raw)
    if dot(n_raw, lat) < 0:
        # bent backwards (hyperextended, or sensor noise on a straight leg): a knee that only flexes does
        # best straight along the hip→heel line, half the bend off on each segment
        n_raw = scale(n_raw, -1.0)
        s = 1.0
    wgt = _smooth(bend, _STRAIGHT_LO, _STRAIGHT_HI)
    n = add(scale(unit(n_raw), wgt), scale(lat, 1 - wgt))
    return s, d, unit(reject(n, d))


# ----------------------------------------------------------------------------------------------------- arms


@njit(cache=True)
def _arm_plane(w0, w1, w2, u0, f0, lo, hi, u, f, planes):
    """Of the four shoulder solutions ``planes`` that put the elbow axis along ± the operator's arm-plane
    normal, the feasible one with the smallest summed segment error: (phi, theta, eps, error), error 1e300
    when none is feasible. It does not depend on the branch, so both branches share it."""
    best_e = 1e300
    pb, tb, eb = 0.0, 0.0, 0.0
    for m in range(4):
        pm = _wrap(planes[2 * m], lo[0], hi[0])
        tm = _wrap(planes[2 * m + 1], lo[1], hi[1])
        if _viol(pm, lo[0], hi[0]) + _viol(tm, lo[1], hi[1]) > 0.0:
            continue
        cpm, spm = math.cos(pm), math.sin(pm)
        ctm, stm = math.cos(tm), math.sin(tm)
        fm = rot_cs(w1, ctm, -stm, rot_cs(w0, cpm, -spm, f))
        em = _wrap(sp1(w2, f0, fm), lo[2], hi[2])
        if _viol(em, lo[2], hi[2]) > 0.0:
            continue
        cem, sem = math.cos(em), math.sin(em)
        u_m = rot_cs(w0, cpm, spm, rot_cs(w1, ctm, stm, u0))
        f_m = rot_cs(w0, cpm, spm, rot_cs(w1, ctm, stm, rot_cs(w2, cem, sem, f0)))
        e_m = angle(u_m, u) + angle(f_m, f)
        if e_m < best_e:
            best_e = e_m
            pb, tb, eb = pm, tm, em
    return pb, tb, eb, best_e


@njit(cache=True)
def _arm_branch(w0, w1, w2, u0, f0, lo, hi, u, f, t_phi, t_theta, sing, bend, n_target, plane):
    """One solution branch of an arm: upper arm exact (the forearm projected on the elbow's plane), blended
    near the shoulder's singularity; where the arm is bent, the plane-matching alternative ``plane`` (from
    :func:`_arm_plane`) when better by a margin. (Each angle's cosine and sine are taken once: trigonometry is
    most of an arm's cost.)"""
    e_b = vrot(w1, t_theta, w2)
    phi_f = sp1(w0, e_b, n_target)
    if abs(phi_f) > math.pi / 2:
        phi_f = phi_f - math.pi * math.copysign(1.0, phi_f)
    phi_alt = bend * phi_f
    phi = _wrap(t_phi + (1.0 - sing) * _angwrap(phi_alt - t_phi), lo[0], hi[0])
    cp, sp = math.cos(phi), math.sin(phi)
    ul = rot_cs(w0, cp, -sp, u)
    theta = _wrap(sp1(w1, u0, ul), lo[1], hi[1])
    ct, st = math.cos(theta), math.sin(theta)
    fl = rot_cs(w1, ct, -st, rot_cs(w0, cp, -sp, f))
    eps = _wrap(sp1(w2, f0, fl), lo[2], hi[2])
    if bend > 0.999 and plane[3] < 1e299:
        ce, se = math.cos(eps), math.sin(eps)
        u_r = rot_cs(w0, cp, sp, rot_cs(w1, ct, st, u0))
        f_r = rot_cs(w0, cp, sp, rot_cs(w1, ct, st, rot_cs(w2, ce, se, f0)))
        err_a = angle(u_r, u) + angle(f_r, f)
        if plane[3] < err_a - _PLANE_MARGIN:
            return plane[0], plane[1], plane[2]
    return phi, theta, eps


@njit(cache=True)
def arm_candidates(w, u0, f0, lo, hi, u, f):
    """The two solution branches (phi, theta, eps of the + root, then of the - root) of one arm whose rest axes
    are w (3, 3), for the operator's upper-arm and forearm directions u, f.

    Each branch first matches the upper arm exactly (the forearm then takes its projection on the elbow's
    plane). Where the arm is bent, the alternative matches the arm's plane instead — the elbow axis along the
    operator's (upper arm × forearm) normal, the forearm exact, the upper arm off within the plane — and is
    taken when its error is the smaller by a margin (a 3-DOF arm cannot match both segments of a 4-DOF one).
    """
    w0 = v3(w[0])
    w1 = v3(w[1])
    w2 = v3(w[2])
    u0_ = v3(u0)
    f0_ = v3(f0)
    t = sp2(w0, w1, u0_, u)
    sing = _smooth(norm(cross(u, w0)), _SING_LO, _SING_HI)
    uf = cross(u, f)
    bend = _smooth(norm(uf), _BEND_LO, _BEND_HI)
    n_target = unit(uf)
    plane = (0.0, 0.0, 0.0, 1e300)
    if bend > 0.999:
        planes = sp2(w0, w1, w2, n_target) + sp2(w0, w1, w2, scale(n_target, -1.0))
        plane = _arm_plane(w0, w1, w2, u0_, f0_, lo, hi, u, f, planes)
    a = _arm_branch(w0, w1, w2, u0_, f0_, lo, hi, u, f, t[0], t[1], sing, bend, n_target, plane)
    b = _arm_branch(w0, w1, w2, u0_, f0_, lo, hi, u, f, t[2], t[3], sing, bend, n_target, plane)
    return a + b


# ---------------------------------------------------------------------------------------------- one frame

#: The order of the rest-geometry tuple :func:`retarget_frame` takes (built by ``Retargeter``).
class RetargetParams(NamedTuple):
    """The robot's rest geometry and the retargeting settings as the compiled code reads them: the standing
    pose (n,) rad; per arm (left, right) joint indices ``arm_idx`` (2, 3), rest axes ``arm_w`` (2, 3, 3), the
    upper arm's and forearm's rest directions ``arm_u0``, ``arm_f0`` (2, 3), limits ``arm_lo``/``arm_hi`` (2, 3)
    rad; the legs as :class:`LegGeometry` lays them out; the trunk roll's joint index (-1: none) and axis (3,);
    the neck's joint indices (2,) (-1: none), axes (2, 3) and limits (2,) rad; the robot's eyes in the camera
    frame ``eyes_cam`` (3,) m; the rotation from the camera to the robot facing it ``R_cam_robot`` (3, 3); the
    head's largest lean (rad), the legs' pitch bias (rad) and the arms' branch hysteresis (rad)."""

    standing: NDArray[np.float64]
    arm_idx: NDArray[np.int64]
    arm_w: NDArray[np.float64]
    arm_u0: NDArray[np.float64]
    arm_f0: NDArray[np.float64]
    arm_lo: NDArray[np.float64]
    arm_hi: NDArray[np.float64]
    leg_idx: NDArray[np.int64]
    leg_w: NDArray[np.float64]
    leg_lo: NDArray[np.float64]
    leg_hi: NDArray[np.float64]
    leg_t0: NDArray[np.float64]
    leg_s0: NDArray[np.float64]
    leg_n0: NDArray[np.float64]
    leg_L: NDArray[np.float64]
    trunk_idx: int
    trunk_w: NDArray[np.float64]
    neck_idx: NDArray[np.int64]
    neck_w: NDArray[np.float64]
    neck_lo: NDArray[np.float64]
    neck_hi: NDArray[np.float64]
    eyes_cam: NDArray[np.float64]
    R_cam_robot: NDArray[np.float64]
    max_lean: float
    leg_bias: float
    hysteresis: float


@njit(cache=True)
def retarget_parts(p, head_cam, ph, rp, look_at, q_row, cand_row):
    """The stateless part of a frame: joint angles ``q_row`` (n,) but for the arms, whose two solution
    branches go to ``cand_row`` (2, 6), for joint positions p (20, 3) (already mirrored in face-to-face mode);
    ``head_cam`` the operator's head in the camera frame (for the gaze), ``ph`` (20, 3) scratch, ``rp`` the
    rest geometry (:class:`RetargetParams`)."""
    (standing, arm_idx, arm_w, arm_u0, arm_f0, arm_lo, arm_hi, leg_idx, leg_w, leg_lo, leg_hi, leg_t0, leg_s0,
     leg_n0, leg_L, trunk_idx, trunk_w, neck_idx, neck_w, neck_lo, neck_hi, eyes_cam, R_cam_robot, max_lean,
     leg_bias, _) = rp  # fmt: skip
    for j in range(standing.shape[0]):
        q_row[j] = standing[j]
    # hip frame
    hc = v3(p[HC])
    z = unit(sub(p[SC], hc))
    yv = unit(reject(sub(p[HL], p[HR]), z))
    xv = cross(yv, z)
    for j in range(20):
        r = sub(p[j], hc)
        ph[j, 0] = dot(r, xv)
        ph[j, 1] = dot(r, yv)
        ph[j, 2] = dot(r, z)
    if leg_bias != 0.0:
        cb, sb = math.cos(leg_bias), math.sin(leg_bias)
        for hj, a, b in ((HL, KL, AL), (HR, KR, AR)):
            for j in (a, b):
                rx = ph[j, 0] - ph[hj, 0]
                rz = ph[j, 2] - ph[hj, 2]
                ph[j, 0] = ph[hj, 0] + cb * rx - sb * rz
                ph[j, 2] = ph[hj, 2] + sb * rx + cb * rz
    sl = unit(sub(ph[SL], ph[SR]))
    rho = 0.0
    if trunk_idx >= 0:
        rho = sp1(trunk_w, (0.0, 1.0, 0.0), sl)
        q_row[trunk_idx] = rho
    # arms: both branches (the choice between them carries state: select_branches)
    for side in range(2):
        sh, el, wr = (SL, EL, WL) if side == 0 else (SR, ER, WR)
        u = vrot(trunk_w, -rho, unit(sub(ph[el], ph[sh])))
        f = vrot(trunk_w, -rho, unit(sub(ph[wr], ph[el])))
        c = arm_candidates(arm_w[side], arm_u0[side], arm_f0[side], arm_lo[side], arm_hi[side], u, f)
        for j in range(6):
            cand_row[side, j] = c[j]
    # legs
    for side in range(2):
        hj, kj, aj = (HL, KL, AL) if side == 0 else (HR, KR, AR)
        frac, d, n = leg_features(ph[hj], ph[kj], ph[aj], leg_L[side, 0], leg_L[side, 1])
        w, lo, hi = leg_w[side], leg_lo[side], leg_hi[side]
        y, r, pt, kn = leg_solve_t(w, lo, hi, leg_t0[side], leg_s0[side], leg_n0[side], leg_L[side, 0],
                                   leg_L[side, 1], d, n, frac)  # fmt: skip
        ap, ar = ankles_t(w, lo, hi, y, r, pt, kn, (0.0, 0.0, 1.0))
        idx = leg_idx[side]
        q_row[idx[0]] = y
        q_row[idx[1]] = r
        q_row[idx[2]] = pt
        q_row[idx[3]] = kn
        q_row[idx[4]] = ap
        q_row[idx[5]] = ar
    # neck
    if neck_idx[0] >= 0:
        if look_at:
            vc_ = sub(head_cam, eyes_cam)
            v = (
                vc_[0] * R_cam_robot[0, 0] + vc_[1] * R_cam_robot[1, 0] + vc_[2] * R_cam_robot[2, 0],
                vc_[0] * R_cam_robot[0, 1] + vc_[1] * R_cam_robot[1, 1] + vc_[2] * R_cam_robot[2, 1],
                vc_[0] * R_cam_robot[0, 2] + vc_[1] * R_cam_robot[1, 2] + vc_[2] * R_cam_robot[2, 2],
            )
        else:
            hx = ph[HEAD, 0] - ph[SC, 0]
            hz = ph[HEAD, 2] - ph[SC, 2]
            lean = min(max(math.atan2(hx, hz), -max_lean), max_lean)
            v = (math.cos(lean), 0.0, -math.sin(lean))
        v = unit(vrot(trunk_w, -rho, v))
        a, b = pick2(sp2(v3(neck_w[0]), v3(neck_w[1]), (1.0, 0.0, 0.0), v), neck_lo[0], neck_hi[0], neck_lo[1],
                     neck_hi[1])  # fmt: skip
        q_row[neck_idx[0]] = a
        q_row[neck_idx[1]] = b


@njit(cache=True)
def select_branches(cand_row, rp, branch_state, q_row, branch_row):
    """Each arm's branch from its two candidates ``cand_row`` (2, 6) into ``q_row``: the one nearer the
    standing pose at first, then the current one until it passes a limit by more than the hysteresis and
    the other is better by as much; ``branch_state`` (2,) carries it over (-1: none yet)."""
    standing, arm_idx, arm_lo, arm_hi, hysteresis = rp.standing, rp.arm_idx, rp.arm_lo, rp.arm_hi, rp.hysteresis
    for side in range(2):
        lo = arm_lo[side]
        hi = arm_hi[side]
        viol0 = 0.0
        viol1 = 0.0
        dist0 = 0.0
        dist1 = 0.0
        for j in range(3):
            s_j = standing[arm_idx[side, j]]
            c0 = cand_row[side, j]
            c1 = cand_row[side, 3 + j]
            viol0 += _viol(c0, lo[j], hi[j])
            viol1 += _viol(c1, lo[j], hi[j])
            dist0 += (c0 - s_j) * (c0 - s_j)
            dist1 += (c1 - s_j) * (c1 - s_j)
        score0 = viol0 * 100.0 + math.sqrt(dist0)
        score1 = viol1 * 100.0 + math.sqrt(dist1)
        cur = branch_state[side]
        if cur < 0:
            cur = 1 if score1 < score0 else 0
        else:
            vc = viol1 if cur == 1 else viol0
            vo = viol0 if cur == 1 else viol1
            if vc > hysteresis and vo < vc - hysteresis:
                cur = 1 - cur
        branch_state[side] = cur
        branch_row[side] = cur
        for j in range(3):
            q_row[arm_idx[side, j]] = cand_row[side, 3 * cur + j]


@njit(cache=True)
def retarget_frame(p, head_cam, ph, cand_row, rp, look_at, branch_state, q_row, branch_row):
    """Joint angles ``q_row`` (n,) for one frame: :func:`retarget_parts` then :func:`select_branches`
    (``cand_row`` (2, 6) scratch)."""
    retarget_parts(p, head_cam, ph, rp, look_at, q_row, cand_row)
    select_branches(cand_row, rp, branch_state, q_row, branch_row)


@njit(cache=True)
def solve_frames(P, head_cam, rp_plain, look_at, branch_state, q_out, branch_out):
    """:func:`retarget_frame` for each frame of P (T, 20, 3) into q_out (T, n), branch_out (T, 2); ``rp_plain``
    the :class:`RetargetParams` as a plain tuple (``kinemimic._jit.plain``)."""
    rp = RetargetParams(*rp_plain)
    ph = np.empty((20, 3))
    cand = np.empty((2, 6))
    for t in range(P.shape[0]):
        retarget_frame(P[t], head_cam[t], ph, cand, rp, look_at, branch_state, q_out[t], branch_out[t])


@njit(cache=True)
def leg_solve_batch(w, lo, hi, t0, s0, n0, L1, L2, d, n, frac, out):
    """:func:`leg_solve_t` for each row of d, n (T, 3) and frac (T,) into out (T, 4)."""
    for t in range(d.shape[0]):
        y, r, p, k = leg_solve_t(w, lo, hi, t0, s0, n0, L1, L2, d[t], n[t], frac[t])
        out[t, 0] = y
        out[t, 1] = r
        out[t, 2] = p
        out[t, 3] = k


@njit(cache=True)
def ankles_batch(w, lo, hi, leg4, up, out):
    """:func:`ankles_t` for each row of leg4 (T, 4) and up (T, 3) into out (T, 2)."""
    for t in range(leg4.shape[0]):
        a, b = ankles_t(w, lo, hi, leg4[t, 0], leg4[t, 1], leg4[t, 2], leg4[t, 3], up[t])
        out[t, 0] = a
        out[t, 1] = b
