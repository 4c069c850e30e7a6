"""Closed-loop imitation in physics: the pipeline runs at 50 Hz on the latest skeleton frame, as it does live,
and the robot's simulated IMU feeds the balance stage (paper §5.4) through :class:`kinemimic.balance.imu.GroundTilt`:
the ground's inclination under the support foot, from the IMU's up and gyroscope and the commanded pose.
"""

from __future__ import annotations

import numpy as np

from kinemimic.balance.imu import GroundTilt, ImuSettings
from kinemimic.pipeline import Pipeline
from kinemimic.sim.physics import CONTROL_DT, SimReport, Simulation
from kinemimic.skeleton import Skeleton, SkeletonSequence

__all__ = ["ImuSettings", "simulate_closed_loop"]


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
    between the two newest, as the runtime's settings allow) with the IMU fed back (``imu``; default
    :class:`ImuSettings`, ``ImuSettings(enabled=False)`` for none).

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
    ground = GroundTilt(robot, imu) if imu.enabled else None
    corr = (0.0, 0.0)
    q_last = first.q
    fall_time = None
    j = 0
    stab = np.zeros(3, np.int64)
    for k in range(ticks):
        if any(floor_tilt_rad):
            set_tilt(min(1.0, t[k] / 2.0))
        while j + 1 < len(frames) and t_seq[frames[j + 1]] <= t[k]:
            j += 1
        if ground is not None:
            corr = ground.update(sim.imu_up(), q_last, sim.gyro())
        src = seq.frame(frames[j])
        pos = src.positions
        if interpolate and j + 1 < len(frames):
            t0_, t1_ = t_seq[frames[j]], t_seq[frames[j + 1]]
            w = min(max((t[k] - t0_) / max(t1_ - t0_, 1e-9), 0.0), 1.0)
            pos = (1 - w) * src.positions + w * seq.positions[frames[j + 1]]
        skel = Skeleton(float(t[k]), pos, src.state, src.body_id)  # the tick's time, as live
        cmd = pipeline.step(skel, imu_rp=corr if ground is not None else None)
        stab[cmd.stability] += 1
        sim.command(cmd.q)
        q_last = cmd.q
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
