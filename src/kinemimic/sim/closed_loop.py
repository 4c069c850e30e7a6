"""Closed-loop imitation in physics: the pipeline runs at 50 Hz on the latest skeleton frame, as it does live,
and the robot's simulated IMU feeds the balance stage (paper §5.4) through
:class:`kinemimic.balance.imu.GroundTilt`: the ground's inclination under the support foot, from the IMU's up
and gyroscope and the commanded pose. The physics loop is :func:`kinemimic.sim.physics.replay`, as for a
recorded motion.
"""

from __future__ import annotations

import numpy as np

from kinemimic.balance.imu import GroundTilt, ImuSettings
from kinemimic.pipeline import Pipeline
from kinemimic.sim.physics import CONTROL_DT, SimReport, Simulation, replay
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
    duration = float(t_seq[frames[-1]])
    ticks = int(np.floor(duration / CONTROL_DT)) + 1
    ground = GroundTilt(robot, imu) if imu.enabled else None
    state = {"corr": (0.0, 0.0), "q_last": first.q, "j": 0}
    stab = np.zeros(3, np.int64)

    def command(k: int, t_k: float) -> np.ndarray:
        """The pipeline's command at tick ``k`` on the newest skeleton (interpolated), the IMU fed back."""
        if any(floor_tilt_rad):
            set_tilt(min(1.0, t_k / 2.0))
        j = state["j"]
        while j + 1 < len(frames) and t_seq[frames[j + 1]] <= t_k:
            j += 1
        state["j"] = j
        if ground is not None:
            state["corr"] = ground.update(sim.imu_up(), state["q_last"], sim.gyro())
        src = seq.frame(frames[j])
        pos = src.positions
        if interpolate and j + 1 < len(frames):
            t0_, t1_ = t_seq[frames[j]], t_seq[frames[j + 1]]
            w = min(max((t_k - t0_) / max(t1_ - t0_, 1e-9), 0.0), 1.0)
            pos = (1 - w) * src.positions + w * seq.positions[frames[j + 1]]
        skel = Skeleton(t_k, pos, src.state, src.body_id)  # the tick's time, as live
        cmd = pipeline.step(skel, imu_rp=state["corr"] if ground is not None else None)
        stab[cmd.stability] += 1
        state["q_last"] = cmd.q
        return cmd.q

    r = replay(sim, first.q, ticks, command, settle_s)
    sim.model.opt.gravity[:] = g0
    counts = dict(zip(("stable", "limit", "corrected"), (int(x) for x in stab), strict=True))
    return SimReport(
        fell=r.fall_time_s is not None,
        fall_time_s=r.fall_time_s,
        duration_s=duration,
        t=r.t,
        com_margin_m=r.com_margin_m,
        tilt_rad=r.tilt_rad,
        height_m=r.height_m,
        foot_slip_m=r.foot_slip_m,
        stability_counts=counts,
        seed=seed,
        ticks_tilt_over_45=r.ticks_tilt_over_45,
    )
