"""Smoothers of joint angles beyond the paper's moving average, chosen by ``FilterSettings.preset``:

- ``"paper"``: the causal moving average of §4.4 (:class:`~kinemimic.filters.correction.MovingAverage`), windows
  in time per group (arms and the rest 0.2 s, legs 0.6 s, trunk 1 s). The default.
- ``"one_euro"``: live, low lag. A One Euro filter per joint (Casiez et al., CHI 2012): an exponential smoother
  whose cut-off rises with the joint's filtered speed, ``fc = min_cutoff + beta·|dq/dt|`` (Hz, rad/s), the speed
  itself smoothed at ``d_cutoff``; each step ``α = 1 / (1 + 1/(2π·fc·dt))``, ``y = y + α·(x − y)``. At rest it is
  a first-order low-pass at ``min_cutoff``: delay ≈ 1/(2π·min_cutoff) on slow motion, white-noise variance
  scaled by α / (2 − α).
- ``"zero_phase"``: offline only (a whole recording). A second-order Butterworth low-pass run forward then
  backward per joint (zero phase, no lag; the magnitude response squared, −6 dB at the cut-off), the ends
  padded by an odd reflection. The outlier gate still runs on the skeleton before it.

Cut-offs are in Hz per group (arms and the rest, legs, trunk), so they mean the same at every rate.

``"auto"`` (the offline commands' default) is not a smoother but a choice by the source, made by
:func:`for_source` before the pipeline is built: motion capture (BVH) has no sensor noise and gets the zero-phase
smoother at ``FilterSettings.clean_hz`` (8, 4 and 2 Hz: arms nearly untouched, the legs and trunk kept within
what the static balance follows); Kinect-class sensors and camera pose get the paper's average.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from kinemimic._jit import njit
from kinemimic.errors import ConfigError

if TYPE_CHECKING:
    from kinemimic.filters.correction import FilterSettings

FloatArray = NDArray[np.float64]

#: the presets :class:`~kinemimic.filters.FilterSettings` accepts
PRESETS = ("paper", "one_euro", "zero_phase")
#: what the offline commands' ``--filter`` takes: a preset, or ``auto`` (by the source, :func:`for_source`)
FILTER_CHOICES = (*PRESETS, "auto")
#: recording formats without sensor noise (motion capture)
CLEAN_FORMATS = frozenset({"bvh"})
#: the presets a live stream can use
LIVE_PRESETS = ("paper", "one_euro")


def per_joint(
    values: tuple[float, float, float], legs: NDArray[np.bool_] | None, trunk: NDArray[np.bool_] | None, n: int
) -> FloatArray:
    """(n,) from a per-group triple (arms and the rest, legs, trunk)."""
    out = np.full(n, float(values[0]))
    if legs is not None:
        out[legs] = values[1]
    if trunk is not None:
        out[trunk] = values[2]
    return out


# ------------------------------------------------------------------------------------------------ One Euro


@njit(cache=True)
def euro_frame(x, t, state, state_t, min_cut, beta, d_cut, out):
    """One frame of the One Euro filter: x (n,) at time t (s) into out (n,); ``state`` (n, 2) the last output
    and the filtered speed (rad/s), ``state_t`` (2,) the last time and whether there was one (0/1);
    ``min_cut``, ``beta`` (n,) Hz and Hz per rad/s, ``d_cut`` the speed's cut-off (Hz)."""
    if state_t[1] == 0.0:
        for j in range(x.shape[0]):
            state[j, 0] = x[j]
            state[j, 1] = 0.0
            out[j] = x[j]
        state_t[0] = t
        state_t[1] = 1.0
        return
    dt = t - state_t[0]
    if dt <= 0.0:
        for j in range(x.shape[0]):
            out[j] = state[j, 0]
        return
    ad = 1.0 / (1.0 + 1.0 / (2.0 * math.pi * d_cut * dt))
    for j in range(x.shape[0]):
        dx = (x[j] - state[j, 0]) / dt
        dxh = state[j, 1] + ad * (dx - state[j, 1])
        fc = min_cut[j] + beta[j] * abs(dxh)
        a = 1.0 / (1.0 + 1.0 / (2.0 * math.pi * fc * dt))
        y = state[j, 0] + a * (x[j] - state[j, 0])
        state[j, 0] = y
        state[j, 1] = dxh
        out[j] = y
    state_t[0] = t


@njit(cache=True)
def _euro_frames(Q, t, state, state_t, min_cut, beta, d_cut, out):
    for i in range(Q.shape[0]):
        euro_frame(Q[i], t[i], state, state_t, min_cut, beta, d_cut, out[i])


class OneEuro:
    """The One Euro filter per joint, streaming (``step``) or over a sequence (``run``), the same compiled
    :func:`euro_frame` either way, the state carried on."""

    def __init__(self, min_cutoff_hz: FloatArray, beta: FloatArray, d_cutoff_hz: float = 1.0) -> None:
        self.min_cut = np.ascontiguousarray(min_cutoff_hz, dtype=np.float64)
        self.beta = np.ascontiguousarray(np.broadcast_to(beta, self.min_cut.shape), dtype=np.float64)
        self.d_cut = float(d_cutoff_hz)
        if np.any(self.min_cut <= 0) or self.d_cut <= 0 or np.any(self.beta < 0):
            raise ValueError("One Euro cut-offs must be positive and beta at least 0")
        self.reset()

    def reset(self) -> None:
        self.state = np.zeros((self.min_cut.shape[0], 2))
        self.state_t = np.zeros(2)

    def step(self, q: FloatArray, t: float) -> FloatArray:
        return self.run(np.asarray(q, dtype=np.float64)[None], np.array([t], dtype=np.float64))[0]

    def run(self, Q: FloatArray, t: FloatArray) -> FloatArray:
        """(T, n) angles at times (T,) s → (T, n)."""
        Q = np.ascontiguousarray(Q, dtype=np.float64)
        out = np.empty_like(Q)
        _euro_frames(Q, np.ascontiguousarray(t, dtype=np.float64), self.state, self.state_t, self.min_cut,
                     self.beta, self.d_cut, out)  # fmt: skip
        return out


# ------------------------------------------------------------------------------------------------ zero phase


def butter2(cutoff_hz: float, rate_hz: float) -> tuple[FloatArray, FloatArray]:
    """(b, a) of a second-order Butterworth low-pass at ``cutoff_hz`` for samples at ``rate_hz`` (bilinear
    transform, the cut-off pre-warped; ``a[0]`` = 1)."""
    if not 0 < cutoff_hz < rate_hz / 2:
        raise ValueError(f"cut-off {cutoff_hz} Hz must lie between 0 and half the rate ({rate_hz / 2:g} Hz)")
    k = math.tan(math.pi * cutoff_hz / rate_hz)
    r2 = math.sqrt(2.0)
    norm = 1.0 / (1.0 + r2 * k + k * k)
    b0 = k * k * norm
    return np.array([b0, 2 * b0, b0]), np.array([1.0, 2 * (k * k - 1) * norm, (1 - r2 * k + k * k) * norm])


@njit(cache=True)
def _iir2(x, b, a, out):
    """Direct form I over x (T,), started as if x had always been x[0] (unit DC gain: no transient)."""
    x1 = x2 = y1 = y2 = x[0]
    for i in range(x.shape[0]):
        y = b[0] * x[i] + b[1] * x1 + b[2] * x2 - a[1] * y1 - a[2] * y2
        x2, x1 = x1, x[i]
        y2, y1 = y1, y
        out[i] = y


def zero_phase(Q: FloatArray, rate_hz: float, cutoff_hz: FloatArray) -> FloatArray:
    """Each column of Q (T, n) filtered forward and backward by :func:`butter2` at its ``cutoff_hz`` (n,);
    the ends padded by an odd reflection of up to three periods of the cut-off. A cut-off at or above half the
    rate leaves the joint as it is."""
    Q = np.asarray(Q, dtype=np.float64)
    T, n = Q.shape
    out = Q.copy()
    if T < 3:
        return out
    for j in range(n):
        fc = float(cutoff_hz[j])
        if fc >= rate_hz / 2:
            continue
        b, a = butter2(fc, rate_hz)
        pad = int(min(T - 1, math.ceil(3 * rate_hz / fc)))
        x = Q[:, j]
        xp = np.concatenate([2 * x[0] - x[pad:0:-1], x, 2 * x[-1] - x[-2 : -pad - 2 : -1]])
        y = np.empty_like(xp)
        _iir2(xp, b, a, y)
        z = np.empty_like(y)
        _iir2(np.ascontiguousarray(y[::-1]), b, a, z)
        out[:, j] = z[::-1][pad : pad + T]
    return out


def for_source(settings: FilterSettings, source_format: str | None) -> FilterSettings:
    """``settings`` with preset ``"auto"`` resolved for a recording of ``source_format`` (``seq.source
    ["format"]``): zero-phase at ``clean_hz`` for motion capture, the paper's average otherwise; any other
    preset is returned as it is."""
    from dataclasses import replace

    if settings.preset != "auto":
        return settings
    if source_format in CLEAN_FORMATS:
        return replace(settings, preset="zero_phase", zero_phase_hz=settings.clean_hz)
    return replace(settings, preset="paper")


def smooth(
    settings: FilterSettings,
    Q: FloatArray,
    t: FloatArray,
    rate_hz: float,
    legs: NDArray[np.bool_] | None = None,
    trunk: NDArray[np.bool_] | None = None,
) -> FloatArray:
    """The smoother of ``settings.preset`` alone over (T, n) angles at times (T,) s sampled at ``rate_hz``
    (groups as ``legs``, ``trunk`` masks), from a fresh state: what the pipeline applies between the
    retargeting and the limits."""
    from kinemimic.filters.correction import MovingAverage, window_samples

    Q = np.asarray(Q, dtype=np.float64)
    n = Q.shape[1]
    if settings.preset == "paper":
        avg = MovingAverage(window_samples(settings, rate_hz, legs, trunk) if legs is not None else
                            window_samples(settings, rate_hz)[np.zeros(n, np.int64)])  # fmt: skip
        return avg.run(Q)
    if settings.preset == "one_euro":
        f = OneEuro(per_joint(settings.one_euro_min_hz, legs, trunk, n),
                    per_joint(settings.one_euro_beta, legs, trunk, n), settings.one_euro_d_hz)  # fmt: skip
        return f.run(Q, t)
    if settings.preset == "zero_phase":
        return zero_phase(Q, rate_hz, per_joint(settings.zero_phase_hz, legs, trunk, n))
    raise ConfigError(f"filter preset {settings.preset!r}: choose one of {', '.join(PRESETS)}")
