"""Configuration correction filters and the motion file."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from kinemimic.errors import InputFormatError
from kinemimic.filters import MovingAverage, OutlierGate, VelocityLimit, clamp
from kinemimic.motion import Motion


def test_batch_and_streaming_filters_agree() -> None:
    rng = np.random.default_rng(0)
    Q = np.cumsum(rng.normal(0, 0.2, (120, 5)), axis=0)
    t = np.arange(120) / 30
    a = MovingAverage(6)
    b = MovingAverage(6)
    assert np.allclose(a.run(Q), np.array([b.step(q) for q in Q]))
    v1 = VelocityLimit(np.full(5, 3.0))
    v2 = VelocityLimit(np.full(5, 3.0))
    x, _ = v1.run(Q, t)
    y = np.array([v2.step(q, tt)[0] for q, tt in zip(Q, t, strict=True)])
    assert np.allclose(x, y)
    assert np.all(np.abs(np.diff(x, axis=0)) <= 3.0 / 30 + 1e-12)


def test_moving_average_is_the_mean_of_the_last_samples() -> None:
    Q = np.arange(20.0)[:, None]
    out = MovingAverage(6).run(Q)
    assert out[10, 0] == pytest.approx(np.mean(np.arange(5, 11)))


def test_outlier_gate_holds_a_kinect_spike_and_accepts_a_lasting_move() -> None:
    P = np.zeros((20, 20, 3))
    P[8, 7] = [0.8, 0.0, 0.0]  # one-frame glitch of the left hand
    P[12:, 3] = [0.0, 0.5, 0.0]  # the head really moved (re-acquisition) and stays
    g = OutlierGate(6.0, 0.05, persist=3)
    out, bad = g.run(P, np.arange(20) / 30)
    assert bad[8, 7] and np.allclose(out[8, 7], 0.0)
    assert np.allclose(out[15:, 3], [0.0, 0.5, 0.0])
    assert g.rejected >= 1


def test_clamp_is_eq_1() -> None:
    lo, hi = np.array([-1.0, 0.0]), np.array([1.0, 2.0])
    out, lim = clamp(np.array([[-3.0, 1.0], [0.5, 5.0]]), lo, hi)
    assert np.array_equal(out, [[-1.0, 1.0], [0.5, 2.0]])
    assert np.array_equal(lim, [[True, False], [False, True]])


def _motion() -> Motion:
    T = 30
    return Motion(
        t=np.arange(T) / 30,
        q=np.random.default_rng(1).normal(size=(T, 3)),
        joint_names=("a", "b", "c"),
        fps=30,
        robot="r",
        mode="show",
        stability=np.zeros(T, np.int8),
        com=np.zeros((T, 3)),
        source="x",
    )


def test_motion_file_round_trip_and_edits(tmp_path: Path) -> None:
    m = _motion()
    p = m.save(tmp_path / "m.npz")
    back = Motion.load(p)
    assert np.array_equal(back.q, m.q) and back.joint_names == m.joint_names and back.fps == 30
    assert len(m.concatenate(m)) == 60
    assert back.speed(2.0).duration_s == pytest.approx(m.duration_s / 2)
    assert len(m.trim(0.2, 0.5)) == 10
    mir = m.mirrored(np.array([2, 1, 0]), np.array([1.0, -1.0, 1.0]))
    assert np.allclose(mir.mirrored(np.array([2, 1, 0]), np.array([1.0, -1.0, 1.0])).q, m.q)


def test_motion_file_faults(tmp_path: Path) -> None:
    with pytest.raises(InputFormatError, match="no such file"):
        Motion.load(tmp_path / "none.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(InputFormatError, match="junk.npz") as err:
        Motion.load(tmp_path / "junk.npz")
    assert "not a .npz archive" in str(err.value) and "pickle" not in str(err.value)
    m = _motion()
    p = m.save(tmp_path / "v.npz")
    z = dict(np.load(p))
    z["format_version"] = np.int64(99)
    np.savez(tmp_path / "v2.npz", **z)
    with pytest.raises(InputFormatError, match="format_version 99"):
        Motion.load(tmp_path / "v2.npz")
