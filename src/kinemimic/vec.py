"""3-vectors as tuples for the compiled kernels: each operation returns a new ``(x, y, z)`` tuple, which numba
keeps in registers, so the per-frame code allocates nothing. Every function also accepts a 1-D array row
(``a[0]``, ``a[1]``, ``a[2]`` are read), so rest geometry stored in arrays mixes freely with tuples.
"""

from __future__ import annotations

import math

from kinemimic._jit import njit


@njit(cache=True)
def v3(a):
    """An array row (or tuple) as a tuple."""
    return (a[0], a[1], a[2])


@njit(cache=True)
def add(a, b):
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


@njit(cache=True)
def sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


@njit(cache=True)
def scale(a, s):
    return (a[0] * s, a[1] * s, a[2] * s)


@njit(cache=True)
def axpy(a, s, b):
    """a + s·b."""
    return (a[0] + s * b[0], a[1] + s * b[1], a[2] + s * b[2])


@njit(cache=True)
def dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@njit(cache=True)
def cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@njit(cache=True)
def norm(a):
    return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


@njit(cache=True)
def unit(a):
    n = max(norm(a), 1e-12)
    return (a[0] / n, a[1] / n, a[2] / n)


@njit(cache=True)
def reject(a, w):
    """a minus its component along unit w."""
    return axpy(a, -dot(a, w), w)


@njit(cache=True)
def rotate(w, theta, v):
    """v rotated by theta about unit axis w (Rodrigues)."""
    c = math.cos(theta)
    s = math.sin(theta)
    k = dot(w, v) * (1.0 - c)
    x = cross(w, v)
    return (v[0] * c + x[0] * s + w[0] * k, v[1] * c + x[1] * s + w[1] * k, v[2] * c + x[2] * s + w[2] * k)


@njit(cache=True)
def rot_cs(w, c, s, v):
    """:func:`rotate` with the angle given by its cosine and sine (rotating by -theta: pass -s)."""
    k = dot(w, v) * (1.0 - c)
    x = cross(w, v)
    return (v[0] * c + x[0] * s + w[0] * k, v[1] * c + x[1] * s + w[1] * k, v[2] * c + x[2] * s + w[2] * k)


@njit(cache=True)
def angle(a, b):
    """The angle between a and b (rad)."""
    c = dot(a, b) / max(norm(a) * norm(b), 1e-12)
    return math.acos(min(max(c, -1.0), 1.0))
