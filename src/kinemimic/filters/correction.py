"""Configuration correction (paper §4.4): outlier gate, moving average, joint limits, velocity limit.

Each filter has a streaming form (``step``, one frame, state kept) and a batch form (``run``, a whole sequence)
that give the same result: both loop a compiled per-frame function (``gate_frame``, ``average_frame``,
``velocity_frame``, which the fused pipeline kernel calls too) over the frames, the state in arrays.

- :class:`OutlierGate` works on the skeleton: a joint that jumps faster than a person can move (the paper
  notes such Kinect errors can throw the robot over) is held at its last accepted position; a jump that
  persists for ``persist`` frames is accepted (the body really is there, e.g. after re-acquisition).
- :class:`MovingAverage`: the mean of the last ``window`` (paper: 6) angle samples.
- :func:`clamp`: eq. (1), each joint between its limits.
- :class:`VelocityLimit`: each joint moves at most ``max_velocity_rad_s · dt`` per frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from kinemimic._jit import njit

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class FilterSettings:
    """``window`` samples averaged (paper: 6; 1 disables) of a ``reference_hz`` stream, which is the same time
    span (0.2 s) at any other rate: a 15 Hz recording averages 3 samples, the 50 Hz loop 10. ``leg_window``
    and ``trunk_window`` are the same for the legs (0.6 s) and the trunk's joints (1 s), which carry the
    balance (``docs/balance.md``). ``max_joint_speed_m_s``: faster skeleton joint motion is an outlier, up to
    ``outlier_margin_m`` of sensor noise; ``persist`` frames after which a jump is accepted;
    ``velocity_limit``: apply the profile's joint velocity limits. ``preset`` the smoother
    (:mod:`kinemimic.filters.smoothing`): ``"paper"`` the moving average above, ``"one_euro"`` (live, low lag;
    ``one_euro_min_hz``, ``one_euro_beta`` (Hz per rad/s) per group: arms and the rest, legs, trunk, and
    ``one_euro_d_hz``) or ``"zero_phase"`` (whole recordings only; ``zero_phase_hz`` per group); ``"auto"``
    is resolved per recording by :func:`kinemimic.filters.smoothing.for_source`: zero-phase at ``clean_hz``
    for motion capture, the paper's average for sensors."""

    window: int = 6
    leg_window: int = 18
    trunk_window: int = 30
    reference_hz: float = 30.0
    max_joint_speed_m_s: float = 6.0
    outlier_margin_m: float = 0.05
    persist: int = 4
    velocity_limit: bool = True
    preset: str = "paper"
    one_euro_min_hz: tuple[float, float, float] = (1.0, 1.0, 0.3)
    one_euro_beta: tuple[float, float, float] = (8.0, 3.0, 0.2)
    one_euro_d_hz: float = 1.0
    zero_phase_hz: tuple[float, float, float] = (3.0, 1.0, 0.5)
    clean_hz: tuple[float, float, float] = (8.0, 4.0, 2.0)


class OutlierGate:
    """Rejects per-joint skeleton jumps faster than ``max_speed`` m/s (plus a margin for sensor noise)."""

    def __init__(self, max_speed_m_s: float = 6.0, margin_m: float = 0.05, persist: int = 4) -> None:
        self.max_speed = max_speed_m_s
        self.margin = margin_m
        self.persist = persist
        self.reset()

    def reset(self) -> None:
        #: the last accepted positions (20, 3) m, their time (1,) s and each joint's count of rejected frames
        self.last_p = np.zeros((20, 3))
        self.last_t = np.array([np.nan])
        self.jumps = np.zeros(20, np.int64)
        self.rejected = 0

    def step(self, p: FloatArray, t: float) -> tuple[FloatArray, NDArray[np.bool_]]:
        """Gated positions (20, 3) and which joints were replaced, for one frame at time ``t`` s."""
        out, mask = self.run(np.asarray(p, dtype=np.float64)[None], np.array([t], dtype=np.float64))
        return out[0], mask[0]

    def run(self, P: FloatArray, t: FloatArray) -> tuple[FloatArray, NDArray[np.bool_]]:
        """Batch form over (T, 20, 3) positions and (T,) times (compiled; the state carries on)."""
        P = np.ascontiguousarray(P, dtype=np.float64)
        out = np.empty_like(P)
        mask = np.zeros(P.shape[:2], np.bool_)
        self.rejected += _gate_frames(P, np.ascontiguousarray(t, dtype=np.float64), self.last_p, self.last_t,
                                      self.jumps, self.max_speed, self.margin, self.persist, out, mask)  # fmt: skip
        return out, mask


@njit(cache=True)
def gate_frame(p, t, last, last_t, count, max_speed, margin, persist, out, mask):  # fmt: skip
    """One frame of :class:`OutlierGate`: p (20, 3) at time t into out (20, 3), mask (20,); state ``last``
    (20, 3), ``last_t`` (1,) (NaN before the first frame), ``count`` (20,). Returns the joints rejected."""
    if np.isnan(last_t[0]):
        for j in range(p.shape[0]):
            for k in range(3):
                out[j, k] = p[j, k]
                last[j, k] = p[j, k]
            mask[j] = False
        last_t[0] = t
        return 0
    rejected = 0
    dt = max(t - last_t[0], 1e-3)
    limit = max_speed * dt + margin
    for j in range(p.shape[0]):
        dx = p[j, 0] - last[j, 0]
        dy = p[j, 1] - last[j, 1]
        dz = p[j, 2] - last[j, 2]
        bad = math.sqrt(dx * dx + dy * dy + dz * dz) > limit
        if bad:
            count[j] += 1
            if count[j] >= persist:  # it stays there: the body really is there
                bad = False
                count[j] = 0
        else:
            count[j] = 0
        mask[j] = bad
        if bad:
            rejected += 1
            for k in range(3):
                out[j, k] = last[j, k]
        else:
            for k in range(3):
                out[j, k] = p[j, k]
                last[j, k] = p[j, k]
    last_t[0] = t
    return rejected


@njit(cache=True)
def _gate_frames(P, t, last, last_t, count, max_speed, margin, persist, out, mask):  # fmt: skip
    rejected = 0
    for i in range(P.shape[0]):
        rejected += gate_frame(P[i], t[i], last, last_t, count, max_speed, margin, persist, out[i], mask[i])
    return rejected


class MovingAverage:
    """Causal mean of the last ``window`` samples per joint; ``window`` is one length or one per joint (n,).
    The samples sit in a ring buffer (``buf``, ``pos`` = next slot and samples seen) the compiled
    :func:`average_frame` updates, so a whole sequence and one frame at a time give the same result."""

    def __init__(self, window: int | NDArray[np.integer] = 6) -> None:
        w = np.atleast_1d(np.asarray(window, dtype=np.int64))
        if np.any(w < 1):
            raise ValueError("window must be at least 1")
        self.windows = w
        self.window = int(w.max())
        self._n = 0
        self.reset()

    def reset(self) -> None:
        self.buf = np.zeros((self.window, max(self._n, 1)))
        self.pos = np.zeros(2, np.int64)

    def ensure(self, n: int) -> None:
        """Size the buffer for n joints (empties it if the size changes)."""
        if self._n != n:
            self._n = n
            self.reset()
        if self.windows.shape[0] != n:
            self.windows = np.broadcast_to(self.windows, (n,)).copy()

    def step(self, q: FloatArray) -> FloatArray:
        return self.run(np.asarray(q, dtype=np.float64)[None])[0]

    def run(self, Q: FloatArray) -> FloatArray:
        """Batch form over (T, n), continuing from the samples earlier calls left in the window."""
        Q = np.ascontiguousarray(Q, dtype=np.float64)
        self.ensure(Q.shape[1])
        out = np.empty_like(Q)
        _average_frames(Q, self.buf, self.pos, self.windows, out)
        return out


@njit(cache=True)
def average_frame(q, buf, pos, windows, out):
    """One sample q (n,) into the ring buffer ``buf`` (W, n); out (n,) the mean of each joint's last
    ``windows[j]`` samples (fewer at the start)."""
    W = buf.shape[0]
    slot = pos[0]
    for j in range(q.shape[0]):
        buf[slot, j] = q[j]
    pos[0] = (slot + 1) % W
    seen = min(pos[1] + 1, W)
    pos[1] = seen
    for j in range(q.shape[0]):
        m = min(windows[j], seen)
        acc = 0.0
        k = slot
        for _ in range(m):
            acc += buf[k, j]
            k = k - 1 if k > 0 else W - 1
        out[j] = acc / m


@njit(cache=True)
def _average_frames(Q, buf, pos, windows, out):
    for i in range(Q.shape[0]):
        average_frame(Q[i], buf, pos, windows, out[i])


@njit(cache=True)
def velocity_frame(q, t, state_q, state_t, v_max, out, lim):
    """One frame of :class:`VelocityLimit`: target q (n,) at time t into out (n,), lim (n,); state ``state_q``
    (n,) the last output, ``state_t`` (2,) its time and whether there was one (0/1)."""
    if state_t[1] == 0.0:
        for j in range(q.shape[0]):
            state_q[j] = q[j]
        state_t[0] = t
        state_t[1] = 1.0
    dt = max(t - state_t[0], 0.0)
    for j in range(q.shape[0]):
        step = v_max[j] * dt
        d = q[j] - state_q[j]
        lim[j] = False
        if d > step:
            state_q[j] += step
            lim[j] = True
        elif d < -step:
            state_q[j] -= step
            lim[j] = True
        else:
            state_q[j] = q[j]
        out[j] = state_q[j]
    state_t[0] = t


@njit(cache=True)
def _velocity_frames(Q, t, state_q, state_t, v_max, out, lim):
    for i in range(Q.shape[0]):
        velocity_frame(Q[i], t[i], state_q, state_t, v_max, out[i], lim[i])


def window_samples(
    settings: FilterSettings,
    rate_hz: float,
    legs: NDArray[np.bool_] | None = None,
    trunk: NDArray[np.bool_] | None = None,
) -> NDArray[np.int64]:
    """Moving-average length (samples) per joint covering the settings' time spans at ``rate_hz``: ``window``
    for every joint, ``leg_window`` for those marked in ``legs``, ``trunk_window`` for those in ``trunk``."""
    n = len(legs) if legs is not None else (len(trunk) if trunk is not None else 1)
    base = np.full(n, settings.window, np.float64)
    if legs is not None:
        base[legs] = settings.leg_window
    if trunk is not None:
        base[trunk] = settings.trunk_window
    return np.maximum(1, np.round(base * rate_hz / settings.reference_hz)).astype(np.int64)


def clamp(q: FloatArray, lo: FloatArray, hi: FloatArray) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Eq. (1): ``q`` clamped to [lo, hi]; returns the clamped angles and where a limit bit."""
    out = np.clip(q, lo, hi)
    return out, out != q


class VelocityLimit:
    """Each joint follows its target at most ``v_max`` rad/s."""

    def __init__(self, v_max_rad_s: FloatArray) -> None:
        self.v_max = np.ascontiguousarray(v_max_rad_s, dtype=np.float64)
        self.reset()

    def reset(self, q: FloatArray | None = None, t: float | None = None) -> None:
        """Forget the last output, or start from ``q`` at time ``t``."""
        self.state_q = np.zeros(self.v_max.shape[0])
        self.state_t = np.zeros(2)
        if q is not None and t is not None:
            self.state_q[:] = q
            self.state_t[:] = (t, 1.0)

    def step(self, q: FloatArray, t: float) -> tuple[FloatArray, NDArray[np.bool_]]:
        out, lim = self.run(np.asarray(q, dtype=np.float64)[None], np.array([t], dtype=np.float64))
        return out[0], lim[0]

    def run(self, Q: FloatArray, t: FloatArray) -> tuple[FloatArray, NDArray[np.bool_]]:
        """Batch form over (T, n) angles and (T,) times (compiled; the state carries on)."""
        Q = np.ascontiguousarray(Q, dtype=np.float64)
        t = np.ascontiguousarray(t, dtype=np.float64)
        out = np.empty_like(Q)
        lim = np.zeros(Q.shape, np.bool_)
        _velocity_frames(Q, t, self.state_q, self.state_t, self.v_max, out, lim)
        return out, lim
