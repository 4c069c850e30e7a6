"""The check of a clip: replay it in MuJoCo physics and mark on its timeline what would go wrong.

Marks (times in s from the motion's first frame, as the timeline shows them):

- ``fall``: the project's fall rule (:mod:`kinemimic.sim.physics`), at the tick it first holds;
- ``low_margin``: stretches where the COM's ground projection is closer than ``low_margin_m`` (default 5 mm)
  to the edge of the support polygon, or outside it;
- ``self_collision``: stretches where two of the robot's own geoms overlap in the replay
  (:mod:`kinemimic.sim.self_collision`);
- ``position_limit`` / ``velocity_limit``: where the commanded motion meets a joint's position limit or moves
  a joint faster than its velocity limit (:func:`~kinemimic.editing.ops.limit_hits`).

:func:`make_it_stand` runs the balance stage (:class:`kinemimic.balance.Balancer`) over a clip's joint angles.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from kinemimic.editing import ops
from kinemimic.motion import Motion

FloatArray = NDArray[np.float64]

LOW_MARGIN_M = 0.005
MARK_KINDS = ("fall", "low_margin", "self_collision", "position_limit", "velocity_limit")


@dataclass(frozen=True)
class Mark:
    """One mark on the timeline: ``kind`` (one of :data:`MARK_KINDS`), ``start_s``/``end_s``, a short
    ``label`` to show and ``detail`` (JSON values)."""

    kind: str
    start_s: float
    end_s: float
    label: str
    detail: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "start_s": round(self.start_s, 3),
            "end_s": round(self.end_s, 3),
            "label": self.label,
            "detail": self.detail,
        }


@dataclass(frozen=True)
class CheckReport:
    """The check: ``marks`` in time order, the replay's ``summary`` (:meth:`SimReport.summary` plus
    ``self_collisions``), the per-tick ``t`` and ``com_margin_m`` for a curve."""

    marks: tuple[Mark, ...]
    summary: dict[str, Any]
    t: FloatArray
    com_margin_m: FloatArray

    @property
    def fell(self) -> bool:
        return bool(self.summary.get("fell"))

    def of_kind(self, kind: str) -> list[Mark]:
        return [m for m in self.marks if m.kind == kind]

    def as_dict(self) -> dict[str, Any]:
        return {"marks": [m.as_dict() for m in self.marks], "summary": self.summary}


def _runs(flags: NDArray[np.bool_]) -> list[tuple[int, int]]:
    if not flags.any():
        return []
    d = np.diff(np.concatenate([[0], flags.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1).tolist(), (np.flatnonzero(d == -1) - 1).tolist(), strict=True))


def check(
    m: Motion,
    robot: Any,
    *,
    seed: int = 0,
    low_margin_m: float = LOW_MARGIN_M,
    backlash: bool = True,
) -> CheckReport:
    """Replay ``m`` on ``robot`` in physics (:func:`kinemimic.sim.simulate_motion`: the standing pose ramped
    into the first frame over 1 s, then the frames at 50 Hz) and return the marks (module docstring)."""
    from kinemimic.sim import simulate_motion
    from kinemimic.sim.self_collision import SelfCollisionDetector, SelfCollisionLog

    if m.joint_names != tuple(robot.joint_names):
        raise ops.EditError(f"the motion holds joints of {m.robot!r}, not of {robot.name!r}")
    det = SelfCollisionDetector(robot)
    log = SelfCollisionLog()

    def frame(sim: Any, t: float) -> None:
        det.log_qpos(log, t, sim.data.qpos)

    rep = simulate_motion(m, robot, seed=seed, frame_callback=frame, backlash=backlash)
    log.finish()
    marks: list[Mark] = []
    if rep.fell and rep.fall_time_s is not None:
        marks.append(Mark("fall", rep.fall_time_s, rep.fall_time_s, "falls"))
    margin = np.asarray(rep.com_margin_m)
    low = ~(margin >= low_margin_m)  # NaN or -inf (no foot on the floor) count as low
    for a, b in _runs(low):
        worst = (
            float(np.nanmin(np.where(np.isfinite(margin[a : b + 1]), margin[a : b + 1], np.nan)))
            if np.isfinite(margin[a : b + 1]).any()
            else None
        )
        marks.append(
            Mark(
                "low_margin", float(rep.t[a]), float(rep.t[b]), "COM margin low",
                {"min_margin_mm": None if worst is None else round(1e3 * worst, 1)},
            )
        )  # fmt: skip
    for t0, t1, a, b, depth in log.events:
        marks.append(
            Mark("self_collision", t0, t1, f"{a} hits {b}", {"bodies": [a, b], "depth_mm": round(1e3 * depth, 2)})
        )
    for h in ops.limit_hits(m, robot):
        marks.append(Mark("position_limit", h.start_s, h.end_s, f"{h.joint} at its {h.kind} limit", h.as_dict()))
    for h in ops.velocity_limit_hits(m, robot):
        marks.append(Mark("velocity_limit", h.start_s, h.end_s, f"{h.joint} too fast", h.as_dict()))
    marks.sort(key=lambda k: (k.start_s, MARK_KINDS.index(k.kind)))
    summary = {**rep.summary(), "self_collisions": log.summary(bodies_checked=det.bodies_checked)}
    return CheckReport(tuple(marks), summary, np.asarray(rep.t), margin)


# --------------------------------------------------------------------------------------------- make it stand

#: A person's leg (hip to ankle, m): the balance stage's single-leg thresholds are in a person's metres.
HUMAN_LEG_M = 0.85


@dataclass(frozen=True)
class StandResult:
    """What :func:`make_it_stand` did: the balanced ``motion``; ``changed_deg`` {joint: largest change (deg)}
    for the joints it moved by more than 0.1°; ``frames_changed``; ``stability`` counts of the balanced
    clip (stable / limit / corrected); ``single_support_s`` the time spent on one foot."""

    motion: Motion
    changed_deg: dict[str, float]
    frames_changed: int
    stability: dict[str, int]
    single_support_s: float

    def as_dict(self) -> dict[str, Any]:
        return {
            "changed_deg": self.changed_deg,
            "frames_changed": self.frames_changed,
            "stability": self.stability,
            "single_support_s": round(self.single_support_s, 3),
        }


def make_it_stand(m: Motion, robot: Any, settings: Any = None) -> StandResult:
    """The balance stage over ``m``'s joint angles (``settings``: a :class:`~kinemimic.balance.BalanceSettings`,
    default the pipeline's), the result kept within the joint limits.

    The stage needs the joint angles and, to tell when to stand on one foot, how high each foot is lifted. An
    edited clip no longer lines up in time with the skeleton it was recorded from, so the lift is read from
    the clip itself: each sole's height in the pelvis frame by forward kinematics, scaled from the robot's leg
    to a person's (:data:`HUMAN_LEG_M`), as the stage's thresholds are in a person's metres."""
    from kinemimic.balance import Balancer, BalanceSettings
    from kinemimic.retarget.solver import Retargeter

    if m.joint_names != tuple(robot.joint_names):
        raise ops.EditError(f"the motion holds joints of {m.robot!r}, not of {robot.name!r}")
    settings = settings or BalanceSettings()
    bal = Balancer(robot, Retargeter(robot), settings)
    q = np.asarray(m.q, dtype=np.float64)
    soles = np.empty((len(m), 2))
    for k in range(len(m)):
        d = robot.kinematics(q[k])
        soles[k, 0] = d.site_xpos[robot.sites["l_sole"]][2]
        soles[k, 1] = d.site_xpos[robot.sites["r_sole"]][2]
    stand = robot.kinematics(robot.standing_q)
    leg = float(-stand.site_xpos[robot.sites["l_sole"]][2])
    heights = (soles - soles.min()) * (HUMAN_LEG_M / max(leg, 1e-6))
    res = bal.run(q, np.asarray(m.t - m.t[0]), np.ascontiguousarray(heights))
    q2 = np.clip(res.q, robot.lower_rad, robot.upper_rad)
    diff = np.abs(q2 - q)
    changed = {
        name: round(float(np.rad2deg(diff[:, j].max())), 2)
        for j, name in enumerate(m.joint_names)
        if diff[:, j].max() > np.deg2rad(0.1)
    }
    frames_changed = int(np.sum(diff.max(axis=1) > np.deg2rad(0.1)))
    stab = np.asarray(res.stability, np.int8)
    counts = {name: int(np.sum(stab == i)) for i, name in enumerate(("stable", "limit", "corrected"))}
    dt = 1.0 / m.fps if m.fps > 0 else 0.0
    out = Motion(
        t=m.t - m.t[0], q=q2, joint_names=m.joint_names, fps=m.fps, robot=m.robot, mode=m.mode, stability=stab,
        com=res.com, source=m.source, meta=dict(m.meta),
    )  # fmt: skip
    return StandResult(out, changed, frames_changed, counts, float(np.sum(res.support != 0)) * dt)
