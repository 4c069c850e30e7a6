"""Camera-to-wire latency: the capture time as the commands' origin, and the moving average's delay."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from kinemimic.filters import FilterSettings
from kinemimic.motion import JointCommand
from kinemimic.runtime import FakeClock, ListSink, OperatorSettings, Runtime, RuntimeSettings
from kinemimic.runtime.latency import camera_latency, filter_delay_s
from kinemimic.skeleton import N_JOINTS, TRACKED, Skeleton
from kinemimic.sources.base import SourceFrame


class _CameraLike:
    """Frames that arrive ``pose_s`` after their capture (the pose stage), as a camera source delivers them."""

    def __init__(self, clock: FakeClock, captures: list[float], pose_s: float) -> None:
        self.clock = clock
        self.frames = [
            SourceFrame((Skeleton(t, np.full((N_JOINTS, 3), 0.1), np.full(N_JOINTS, TRACKED, np.int8), 1),),
                        t + pose_s, i, t)
            for i, t in enumerate(captures)
        ]  # fmt: skip
        self.next = 0

    def start(self) -> None: ...

    def get(self):
        if self.next < len(self.frames) and self.frames[self.next].t_arrival <= self.clock.now():
            self.next += 1
            return self.frames[self.next - 1]
        return None

    def latest(self):
        return self.frames[self.next - 1] if self.next else None

    def close(self) -> None: ...

    @property
    def done(self) -> bool:
        return self.next >= len(self.frames)

    def stats(self):
        return {"kind": "camera", "frames": self.next, "capture_time": True, "pose_ms": {"n": 0}}


class _Pipe:
    def __init__(self) -> None:
        self.robot = SimpleNamespace(standing_q=np.zeros(2), max_velocity_rad_s=np.full(2, 50.0))
        self.mode = "show"
        self.settings = SimpleNamespace(filters=FilterSettings())
        self.stream_rate_hz = 50.0

    def step(self, s: Skeleton) -> JointCommand:
        return JointCommand(s.t, np.zeros(2))

    def hold(self, t: float) -> JointCommand:
        return JointCommand(t, np.zeros(2), held=True)

    def reset(self) -> None: ...


def test_commands_carry_the_capture_time_and_the_watchdog_the_arrival() -> None:
    clock = FakeClock()
    pose_s = 0.4  # a slow pose stage: each frame arrives 0.4 s after its capture
    captures = list(np.arange(0.0, 3.0, 0.2))
    src = _CameraLike(clock, captures, pose_s)
    sink = ListSink(clock)
    settings = RuntimeSettings(operator=OperatorSettings(policy="first"))
    rt = Runtime(_Pipe(), src, [sink], clock, settings)
    rt.run(duration_s=3.0)
    origins = [a for a in sink.arrivals if a is not None]
    # every frame drove a command, stamped with its capture time (not its arrival), and none was held back
    # by the watchdog although each is 0.4 s old on arrival (its hold threshold is 0.5 s)
    assert origins == pytest.approx([c for c in captures if c + pose_s < 3.0])
    st = rt.stats()
    wire = st["camera_to_wire_ms"]["capture_to_wire"]
    assert wire["p50"] == pytest.approx(pose_s * 1e3, abs=20.0)  # capture to the next tick after arrival
    assert st["camera_to_wire_ms"]["step_rate_hz"] == pytest.approx(5.0, rel=0.05)


def test_filter_delay_is_half_the_window_at_the_step_rate() -> None:
    pipe = _Pipe()
    d = filter_delay_s(pipe, 50.0)
    f = FilterSettings()
    # windows at 50 Hz: window * 50 / 30 samples; a mean of W samples lags (W - 1) / 2 of them
    for key, w in (("arms", f.window), ("legs", f.leg_window), ("trunk", f.trunk_window)):
        n = round(w * 50.0 / f.reference_hz)
        assert d[key] == pytest.approx((n - 1) / 2 / 50.0)
    # the same windows stepped at 25 Hz (once per 25 Hz frame) lag twice as long
    assert filter_delay_s(pipe, 25.0)["arms"] == pytest.approx(2 * d["arms"])
    # checked against the filter itself: a ramp through a moving average of W samples comes out (W-1)/2 late
    from kinemimic.filters import MovingAverage

    n = round(f.window * 50.0 / f.reference_hz)
    ma = MovingAverage(n)
    ramp = np.arange(200.0)[:, None]
    out = ma.run(ramp)
    assert float(ramp[150, 0] - out[150, 0]) == pytest.approx((n - 1) / 2)
    out = camera_latency({"capture_time": True, "pose_ms": None}, [0.1, 0.2], pipe, [0.02] * 10)
    c = out["camera_to_wire_ms"]
    assert c["p50"] == pytest.approx(150.0 + d["arms"] * 1e3, abs=0.01)
    assert camera_latency({"kind": "udp"}, [0.1], pipe, []) == {}
