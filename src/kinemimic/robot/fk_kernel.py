"""Forward kinematics of a MuJoCo model's hinge tree, compiled with numba, for whole sequences at once: the COM
(paper eq. 2) and chosen joint anchors per frame, with the root at the origin. The same arithmetic as
``mujoco.mj_kinematics`` (body offset, then each hinge rotating about its anchor); ``tests/test_robot.py``
checks it against MuJoCo.
"""

from __future__ import annotations

import math

import numpy as np

from kinemimic._jit import njit


def quat_to_mat(quat: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of unit quaternions (..., 4) in MuJoCo's (w, x, y, z) order."""
    w, x, y, z = quat[..., 0], quat[..., 1], quat[..., 2], quat[..., 3]
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


@njit(cache=True, inline="always")
def _matmul_into(A, B, out):
    for i in range(3):
        for j in range(3):
            out[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]


@njit(cache=True)
def fk_frame(qpos, parent, body_pos, body_R, body_ipos, mass, body_jnt0, body_jntn, jnt_hinge, jnt_pos, jnt_axis,
             jnt_qadr, want, xpos, xmat, anchor, com_out, anc_out):  # fmt: skip
    """One row ``qpos`` (nq,): the COM into com_out (3,) and the anchors of joints ``want`` (k,) into anc_out
    (k, 3); ``xpos`` (nb, 3), ``xmat`` (nb, 3, 3) (body 0 the identity), ``anchor`` (nj, 3) are scratch.

    Bodies must be listed parents first (MuJoCo's order); joints other than hinges (the root's free joint) are
    left at their identity, so the root sits at the origin.
    """
    nb = parent.shape[0]
    M = 0.0
    cx = 0.0
    cy = 0.0
    cz = 0.0
    for b in range(1, nb):
        p = parent[b]
        for i in range(3):
            xpos[b, i] = (xpos[p, i] + xmat[p, i, 0] * body_pos[b, 0] + xmat[p, i, 1] * body_pos[b, 1]
                          + xmat[p, i, 2] * body_pos[b, 2])  # fmt: skip
        _matmul_into(xmat[p], body_R[b], xmat[b])
        for jj in range(body_jnt0[b], body_jnt0[b] + body_jntn[b]):
            if not jnt_hinge[jj]:  # the free root: at the origin, unrotated
                for i in range(3):
                    xpos[b, i] = 0.0
                    for j in range(3):
                        xmat[b, i, j] = 1.0 if i == j else 0.0
                continue
            for i in range(3):
                anchor[jj, i] = (xpos[b, i] + xmat[b, i, 0] * jnt_pos[jj, 0] + xmat[b, i, 1] * jnt_pos[jj, 1]
                                 + xmat[b, i, 2] * jnt_pos[jj, 2])  # fmt: skip
            ang = qpos[jnt_qadr[jj]]
            ux, uy, uz = jnt_axis[jj, 0], jnt_axis[jj, 1], jnt_axis[jj, 2]
            c = math.cos(ang)
            s = math.sin(ang)
            C = 1.0 - c
            r00, r01, r02 = c + ux * ux * C, ux * uy * C - uz * s, ux * uz * C + uy * s
            r10, r11, r12 = uy * ux * C + uz * s, c + uy * uy * C, uy * uz * C - ux * s
            r20, r21, r22 = uz * ux * C - uy * s, uz * uy * C + ux * s, c + uz * uz * C
            for i in range(3):
                a0, a1, a2 = xmat[b, i, 0], xmat[b, i, 1], xmat[b, i, 2]
                xmat[b, i, 0] = a0 * r00 + a1 * r10 + a2 * r20
                xmat[b, i, 1] = a0 * r01 + a1 * r11 + a2 * r21
                xmat[b, i, 2] = a0 * r02 + a1 * r12 + a2 * r22
            for i in range(3):
                xpos[b, i] = anchor[jj, i] - (xmat[b, i, 0] * jnt_pos[jj, 0] + xmat[b, i, 1] * jnt_pos[jj, 1]
                                              + xmat[b, i, 2] * jnt_pos[jj, 2])  # fmt: skip
        m = mass[b]
        M += m
        ix, iy, iz = body_ipos[b, 0], body_ipos[b, 1], body_ipos[b, 2]
        cx += m * (xpos[b, 0] + xmat[b, 0, 0] * ix + xmat[b, 0, 1] * iy + xmat[b, 0, 2] * iz)
        cy += m * (xpos[b, 1] + xmat[b, 1, 0] * ix + xmat[b, 1, 1] * iy + xmat[b, 1, 2] * iz)
        cz += m * (xpos[b, 2] + xmat[b, 2, 0] * ix + xmat[b, 2, 1] * iy + xmat[b, 2, 2] * iz)
    M += mass[0]
    com_out[0] = cx / M
    com_out[1] = cy / M
    com_out[2] = cz / M
    for k in range(want.shape[0]):
        for i in range(3):
            anc_out[k, i] = anchor[want[k], i]


@njit(cache=True)
def fk_scratch(nb, nj):
    """Scratch for :func:`fk_frame`: xpos (nb, 3), xmat (nb, 3, 3) with body 0 the identity, anchor (nj, 3)."""
    xpos = np.zeros((nb, 3))
    xmat = np.zeros((nb, 3, 3))
    for i in range(3):
        xmat[0, i, i] = 1.0
    return xpos, xmat, np.zeros((nj, 3))


@njit(cache=True)
def fk_pose(q, fk, want, qpos, xpos, xmat, anchor, com_out, anc_out):
    """:func:`fk_frame` for command joint angles ``q`` (n,): written into ``qpos`` (the other coordinates as
    they are) by ``fk`` (``RobotModel.fk_params``), the COM into ``com_out`` (3,) and the anchors of joints
    ``want`` into ``anc_out`` (k, 3)."""
    parent, b_pos, b_R, b_ipos, mass, jnt0, jntn, hinge, jpos, jaxis, qadr, _, qidx = fk
    for j in range(q.shape[0]):
        qpos[qidx[j]] = q[j]
    fk_frame(qpos, parent, b_pos, b_R, b_ipos, mass, jnt0, jntn, hinge, jpos, jaxis, qadr, want, xpos, xmat, anchor,
             com_out, anc_out)  # fmt: skip


@njit(cache=True)
def com_and_anchors(qpos, parent, body_pos, body_R, body_ipos, mass, body_jnt0, body_jntn, jnt_hinge,
                    jnt_pos, jnt_axis, jnt_qadr, want, com_out, anc_out):  # fmt: skip
    """:func:`fk_frame` for each row of ``qpos`` (T, nq): the COM (T, 3) and the anchors (T, k, 3)."""
    xpos, xmat, anchor = fk_scratch(parent.shape[0], jnt_hinge.shape[0])
    for t in range(qpos.shape[0]):
        fk_frame(qpos[t], parent, body_pos, body_R, body_ipos, mass, body_jnt0, body_jntn, jnt_hinge, jnt_pos,
                 jnt_axis, jnt_qadr, want, xpos, xmat, anchor, com_out[t], anc_out[t])  # fmt: skip
