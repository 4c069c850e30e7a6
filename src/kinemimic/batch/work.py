"""The per-file work that ``retarget``, ``simulate`` and ``batch`` share: one recording to one motion, one
motion through physics.

Nothing here imports Dask: the commands call these functions directly, ``batch`` calls them on its workers.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from kinemimic.bench.metrics import delivered, fidelity, joint_groups, jumps
from kinemimic.errors import ConfigError
from kinemimic.motion import Motion
from kinemimic.pipeline import Pipeline, PipelineResult, PipelineSettings
from kinemimic.robot.model import RobotModel

__all__ = [
    "MULTI_BODY_FORMATS",
    "RetargetOutcome",
    "SimOutcome",
    "retarget_file",
    "self_collision_possible",
    "simulate_file",
]

#: Formats with several bodies per frame, where ``body`` chooses one.
MULTI_BODY_FORMATS = ("ntu_rgbd",)


@dataclass
class RetargetOutcome:
    """``summary``: the dict ``retarget --json`` prints; ``result`` the pipeline's; ``seconds`` of work
    (reading, retargeting, writing); ``format`` the recording's."""

    summary: dict[str, Any]
    result: PipelineResult
    seconds: float
    format: str = ""


@dataclass
class SimOutcome:
    """``summary``: the dict ``simulate --json`` prints; ``self_collision_ticks``: control ticks with a contact
    between two of the robot's own geoms (None when not counted, or when the model lets none of its parts touch
    another: :func:`self_collision_possible`); ``seconds`` of physics."""

    summary: dict[str, Any]
    self_collision_ticks: int | None
    seconds: float


def retarget_file(
    input: str | Path,
    output: str | Path,
    robot: RobotModel,
    settings: PipelineSettings,
    format: str | None = None,
    body: int | str | None = None,
    csv: str | Path | None = None,
    keep_skeleton: bool = False,
) -> RetargetOutcome:
    """Read ``input`` (any format :func:`kinemimic.sources.load` reads; ``body`` for multi-body formats),
    retarget it onto ``robot`` and write the motion to ``output`` (``.npz``; ``.csv``; ``.mcap`` or a name
    without an extension: a ROS 2 bag; atomically), and ``csv`` too when given; ``keep_skeleton`` keeps the
    source skeleton in the motion file (a bag always does)."""
    from kinemimic.filters import for_source
    from kinemimic.sources import detect_format, load

    t0 = time.perf_counter()
    fmt = detect_format(input) if format is None else format
    options: dict[str, Any] = {}
    if body is not None:
        if fmt not in MULTI_BODY_FORMATS:
            raise ConfigError(f"--body {body}: {input} is {fmt}, one body per file (--body is for NTU RGB+D)")
        options["body"] = body
    seq = load(input, fmt, **options)
    # --filter auto: the smoother the source needs (motion capture is clean, sensors are noisy)
    settings = replace(settings, filters=for_source(settings.filters, seq.source.get("format", fmt)))
    pipe = Pipeline(robot, settings)
    res = pipe.run(seq)
    fid = fidelity(robot, res.positions_used, res.motion.q, settings.mode, mask=res.tracked)
    out = Path(output)
    motion = res.motion
    bag = out.suffix.lower() == ".mcap" or out.suffix == ""
    if keep_skeleton or bag:
        motion = replace(motion, skeleton=seq.positions, skeleton_state=seq.state)
    if out.suffix.lower() == ".csv":
        res.motion.to_csv(out)
    elif bag:
        from kinemimic.ros2 import write_bag

        write_bag(motion, robot, out)
    else:
        motion.save(out)
    if csv:
        res.motion.to_csv(csv)
    # what the robot receives: smoothness and lag behind the operator (kinemimic.bench.metrics.delivered)
    got = delivered(robot, [(res.positions_used, res.motion.q, res.motion.t)], settings.mode)
    # jumps: the closed form's own output (a switch of arm branch, the shoulder's singular cone) and what the
    # robot receives after the filters and velocity limits
    arms = joint_groups(robot)["arms"]
    raw = pipe.retargeter.solve(res.positions_used, mode=settings.mode).q
    jumped = {"retarget": jumps(raw, res.motion.t, arms), "delivered": jumps(res.motion.q, res.motion.t, arms)}
    summary = {
        "output": str(out),
        "frames": len(res.motion),
        "fps": round(res.motion.fps, 3),
        "robot": robot.name,
        "mode": settings.mode,
        "balance": settings.balance.enabled,
        "joint_names": list(robot.joint_names),
        "fidelity_deg": fid.summary(),
        "filter": settings.filters.preset,
        "smoothness": got["smoothness"],
        "lag_ms": got["lag_ms"],
        "arm_jumps": {k: v["frames"] for k, v in jumped.items()},
        "limit_hits": res.limit_hits,
        "outliers_rejected": res.outliers_rejected,
        "ms_per_frame": round(res.ms_per_frame, 4),
        "stability": {
            n: int(np.sum(res.motion.stability == i)) for i, n in enumerate(("stable", "limit", "corrected"))
        },
    }
    if seq.source.get("format") == "video":  # through the pose model: its speed and the operator
        summary["video"] = {k: seq.source[k] for k in ("frames", "pose_fps", "pose_ms", "people", "operator")}
    return RetargetOutcome(summary, res, time.perf_counter() - t0, fmt)


def self_collision_possible(robot: RobotModel) -> bool:
    """True when two geoms of the robot on different bodies can collide in MuJoCo (contype / conaffinity)."""
    m = robot.model
    own = [g for g in range(m.ngeom) if m.geom_bodyid[g] != 0]
    ct, ca, body = m.geom_contype, m.geom_conaffinity, m.geom_bodyid
    return any(
        body[a] != body[b] and ((ct[a] & ca[b]) or (ct[b] & ca[a])) for i, a in enumerate(own) for b in own[i + 1 :]
    )


def simulate_file(
    motion: Motion,
    robot: RobotModel,
    seed: int = 0,
    frame_callback: Any = None,
    count_self_collisions: bool = False,
) -> SimOutcome:
    """Replay ``motion`` on ``robot`` in MuJoCo physics (:func:`kinemimic.sim.simulate_motion`);
    ``frame_callback(sim, t)`` after each control tick; ``count_self_collisions`` counts the ticks with a
    contact between two geoms of the robot itself."""
    from kinemimic.sim import simulate_motion

    t0 = time.perf_counter()
    callback = frame_callback
    counter: list[int] = [0]
    if count_self_collisions:
        own = np.asarray(robot.model.geom_bodyid) != 0

        def callback(sim: Any, t: float) -> None:
            d = sim.data
            for i in range(d.ncon):
                c = d.contact[i]
                if own[c.geom1] and own[c.geom2]:
                    counter[0] += 1
                    break
            if frame_callback is not None:
                frame_callback(sim, t)

    rep = simulate_motion(motion, robot, seed=seed, frame_callback=callback)
    counted = count_self_collisions and self_collision_possible(robot)
    return SimOutcome(rep.summary(), counter[0] if counted else None, time.perf_counter() - t0)
