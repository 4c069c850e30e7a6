"""Closed-loop imitation in physics: the pipeline runs at 50 Hz on the latest skeleton frame, as it does live,
and the robot's simulated IMU feeds the balance stage (paper §5.4).

The IMU correction: the balance wants V — the direction from the support to the COM — to be the world's up.
The IMU tells where the world's up really is in the torso frame; the small rotation between the two (the
robot leans more than its model says, through servo compliance, backlash or a tilted floor) is integrated
and added to V as an inclination (roll, pitch), so the ankles turn the robot back until the two agree.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from kinemimic.pipeline import Pipeline
from kinemimic.sim.physics import CONTROL_DT, SimReport, Simulation
from kinemimic.skeleton import Skeleton, SkeletonSequence

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class ImuSettings:
    """``gain``: fraction of the measured lean corrected per 50 Hz tick (integral); ``limit_deg``: the
    correction's bound; ``leak``: fraction of the integral forgotten per tick; ``proportional``: the fraction of
    the lean added at once (not integrated); ``damping``: seconds of the lean's rate added (s)."""

    enabled: bool = True
    gain: float = 0.03
    limit_deg: float = 12.0
    leak: float = 0.0
    proportional: float = 0.0
    damping: float = 0.0


def simulate_closed_loop(
    seq: SkeletonSequence,
    pipeline: Pipeline,
    seed: int = 0,
    settle_s: float = 1.0,
    imu: ImuSettings | None = None,
    floor_tilt_rad: tuple[float, float] = (0.0, 0.0),
    interpolate: bool = True,
) -> SimReport:
    """Imitate ``seq`` live in physics (ticks at 50 Hz, each on the newest skeleton frame, or interpolated
    between the two newest, as the runtime's settings allow) with the IMU fed back.

    ``floor_tilt_rad`` (about x, about y) tilts gravity instead of the floor — the same physics as a tilted
    ground — ramped in over the first two seconds, as if the robot were carried onto a slope.
    """
    imu = imu or ImuSettings()
    robot = pipeline.robot
    sim = Simulation(robot, seed=seed)
    g0 = sim.model.opt.gravity.copy()

    def set_tilt(frac: float) -> None:
        g = 9.81
        ax, ay = floor_tilt_rad[0] * frac, floor_tilt_rad[1] * frac
        sim.model.opt.gravity[:] = (
            g * np.sin(ay),
            -g * np.sin(ax) * np.cos(ay),
            -g * np.cos(ax) * np.cos(ay),
        )

    pipeline.reset()
    tracked = seq.tracked
    frames = [i for i in range(len(seq)) if tracked[i]]
    if not frames:
        raise ValueError("no tracked frame")
    t_seq = seq.t - seq.t[frames[0]]
    first = pipeline.step(seq.frame(frames[0]))
    n_settle = int(round(settle_s / CONTROL_DT))
    for k in range(n_settle):
        w = 0.5 - 0.5 * np.cos(np.pi * (k + 1) / n_settle)
        sim.command((1 - w) * robot.standing_q + w * first.q)
        sim.advance()
    duration = float(t_seq[frames[-1]])
    ticks = int(np.floor(duration / CONTROL_DT)) + 1
    t = np.arange(ticks) * CONTROL_DT
    margin = np.full(ticks, np.nan)
    tilt = np.zeros(ticks)
    height = np.zeros(ticks)
    corr = np.zeros(2)
    integral = np.zeros(2)
    e_prev: FloatArray | None = None
    lim = np.deg2rad(imu.limit_deg)
    fall_time = None
    j = 0
    stab = np.zeros(3, np.int64)
    up_cmd = pipeline.last_up_robot
    for k in range(ticks):
        if any(floor_tilt_rad):
            set_tilt(min(1.0, t[k] / 2.0))
        while j + 1 < len(frames) and t_seq[frames[j + 1]] <= t[k]:
            j += 1
        if imu.enabled:
            R = sim.data.xmat[robot.root_body].reshape(3, 3)
            up_meas = R.T @ (-sim.model.opt.gravity / np.linalg.norm(sim.model.opt.gravity))
            e = np.cross(up_meas, up_cmd)  # small rotation taking the measured up onto the intended one
            integral = np.clip((1.0 - imu.leak) * integral + imu.gain * e[:2], -lim, lim)
            rate = (e[:2] - e_prev) / CONTROL_DT if e_prev is not None else np.zeros(2)
            e_prev = e[:2].copy()
            corr = np.clip(integral + imu.proportional * e[:2] + imu.damping * rate, -lim, lim)
        src = seq.frame(frames[j])
        pos = src.positions
        if interpolate and j + 1 < len(frames):
            t0_, t1_ = t_seq[frames[j]], t_seq[frames[j + 1]]
            w = min(max((t[k] - t0_) / max(t1_ - t0_, 1e-9), 0.0), 1.0)
            pos = (1 - w) * src.positions + w * seq.positions[frames[j + 1]]
        skel = Skeleton(float(t[k]), pos, src.state, src.body_id)  # the tick's time, as live
        cmd = pipeline.step(skel, imu_rp=(float(corr[0]), float(corr[1])) if imu.enabled else None)
        up_cmd = pipeline.last_up_robot
        stab[cmd.stability] += 1
        sim.command(cmd.q)
        if k % 5 == 0:
            sim.set_intended_tilt(cmd.q)
        sim.advance()
        margin[k] = sim.com_margin()
        tilt[k] = sim.tilt()
        height[k] = sim.height()
        if sim.fallen():
            fall_time = float(t[k])
            margin, tilt, height, t = margin[: k + 1], tilt[: k + 1], height[: k + 1], t[: k + 1]
            break
    sim.model.opt.gravity[:] = g0
    counts = dict(zip(("stable", "limit", "corrected"), (int(x) for x in stab), strict=True))
    return SimReport(
        fell=fall_time is not None,
        fall_time_s=fall_time,
        duration_s=duration,
        t=t,
        com_margin_m=margin,
        tilt_rad=tilt,
        height_m=height,
        foot_slip_m=0.0,
        stability_counts=counts,
        seed=seed,
    )
