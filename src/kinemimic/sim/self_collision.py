"""Self-collision: contacts between the robot's own geoms, from its MuJoCo model.

The physics model lets the robot's geoms touch only the floor, so a copy of the model is made in which every
robot geom that collides at all (``contype`` or ``conaffinity`` set: visual-only meshes stay out) collides with
every other and the world's geoms (the floor) with none. MuJoCo's own filter leaves out parent-child body pairs;
pairs of bodies already in contact in the standing pose are left out as well (they touch by design). A contact
counts when the geoms overlap by more than ``depth_m`` (default 1 mm): grazing is not a collision.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

DEPTH_M = 0.001


@dataclass
class SelfCollisionLog:
    """Self-collisions over a replay: ``events`` (start s, end s, body a, body b, deepest overlap m), one per
    run of ticks in which a pair stays in contact; ``ticks`` how many ticks had one."""

    events: list[tuple[float, float, str, str, float]] = field(default_factory=list)
    ticks: int = 0
    _open: dict[tuple[int, int], list[float]] = field(default_factory=dict)
    _names: dict[tuple[int, int], tuple[str, str]] = field(default_factory=dict)

    def add(self, t: float, pairs: dict[tuple[int, int], float], names: dict[tuple[int, int], tuple[str, str]]) -> None:
        """Record the pairs in contact at tick time ``t`` (pair -> overlap m)."""
        self.ticks += int(bool(pairs))
        for p in list(self._open):
            if p not in pairs:
                self._close(p)
        for p, depth in pairs.items():
            if p in self._open:
                ev = self._open[p]
                ev[1] = t
                ev[2] = max(ev[2], depth)
            else:
                self._open[p] = [t, t, depth]
                self._names[p] = names[p]

    def _close(self, p: tuple[int, int]) -> None:
        t0, t1, depth = self._open.pop(p)
        a, b = self._names[p]
        self.events.append((t0, t1, a, b, depth))

    def finish(self) -> SelfCollisionLog:
        for p in list(self._open):
            self._close(p)
        self.events.sort()
        return self

    def summary(self, first: int = 5, bodies_checked: int | None = None) -> dict[str, Any]:
        """``{"count": events, "ticks": ..., "first_s": [start times of the first few], "pairs": [...]}``, and
        ``bodies_checked`` (the detector's) when given."""
        ev = sorted(self.events)
        extra = {} if bodies_checked is None else {"bodies_checked": bodies_checked}
        return {
            **extra,
            "count": len(ev),
            "ticks": self.ticks,
            "first_s": [round(e[0], 3) for e in ev[:first]],
            "pairs": [
                {
                    "start_s": round(e[0], 3),
                    "end_s": round(e[1], 3),
                    "bodies": [e[2], e[3]],
                    "depth_mm": round(1e3 * e[4], 2),
                }
                for e in ev[:first]
            ],
        }


class SelfCollisionDetector:
    """Finds the robot's contacts with itself at a configuration (see the module docstring)."""

    def __init__(self, robot: Any, depth_m: float = DEPTH_M) -> None:
        self.robot = robot
        self.depth_m = float(depth_m)
        m = copy.deepcopy(robot.model)
        for g in range(m.ngeom):
            if m.geom_bodyid[g] == 0 or not (m.geom_contype[g] or m.geom_conaffinity[g]):
                m.geom_contype[g] = 0
                m.geom_conaffinity[g] = 0
            else:
                m.geom_contype[g] = 1
                m.geom_conaffinity[g] = 1
        # the bodies' aggregates, which the broad phase reads, as the OR of their geoms'
        m.body_contype[:] = 0
        m.body_conaffinity[:] = 0
        for g in range(m.ngeom):
            b = m.geom_bodyid[g]
            m.body_contype[b] |= m.geom_contype[g]
            m.body_conaffinity[b] |= m.geom_conaffinity[g]
        m.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_FILTERPARENT)
        self.model = m
        self.data = mujoco.MjData(m)
        self._geom_body = np.asarray(m.geom_bodyid, dtype=np.int64)
        #: how many of the robot's bodies have a geom that can collide (a model with geoms on its feet alone,
        #: such as OP3 without meshes, cannot show a self-collision)
        self.bodies_checked = len({int(b) for b in self._geom_body[np.asarray(m.geom_contype) > 0]})
        self._excluded = np.zeros((m.nbody, m.nbody), dtype=bool)
        #: body pairs in contact in the standing pose (left out: they touch by design)
        self.excluded: set[tuple[int, int]] = set(self._pairs(robot.qpos(robot.standing_q), depth=-np.inf))
        for a, b in self.excluded:
            self._excluded[a, b] = self._excluded[b, a] = True
        self._compile_excludes()

    def _compile_excludes(self) -> None:
        """The same model compiled with the standing pairs excluded, so MuJoCo does not make their contacts
        every tick (the filter in :meth:`_pairs` stays, in case the compile differs or fails)."""
        if not self.excluded:
            return
        m = self.model
        try:
            spec = self.robot.spec()
            for g in spec.geoms:
                on = g.parent.name != "world" and (g.contype or g.conaffinity)
                g.contype = g.conaffinity = 1 if on else 0
            for a, b in sorted(self.excluded):
                spec.add_exclude(bodyname1=self._body_name(a), bodyname2=self._body_name(b))
            m2 = spec.compile()
        except (ValueError, AttributeError, TypeError):
            return
        if (m2.nq, m2.nbody, m2.ngeom) != (m.nq, m.nbody, m.ngeom) or not np.array_equal(m2.geom_bodyid, m.geom_bodyid):
            return
        m2.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_FILTERPARENT)
        self.model = m2
        self.data = mujoco.MjData(m2)

    def _body_name(self, b: int) -> str:
        return mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_BODY, b) or f"body{b}"

    def _pairs(self, qpos: FloatArray, depth: float | None = None) -> dict[tuple[int, int], float]:
        m, d = self.model, self.data
        d.qpos[:] = qpos
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        if d.ncon == 0:
            return {}
        lim = self.depth_m if depth is None else depth
        bodies = self._geom_body[d.contact.geom[: d.ncon]]  # (ncon, 2)
        over = -np.asarray(d.contact.dist[: d.ncon])
        keep = (over > lim) & ~self._excluded[bodies[:, 0], bodies[:, 1]] & (bodies[:, 0] != bodies[:, 1])
        out: dict[tuple[int, int], float] = {}
        for (b1, b2), o in zip(bodies[keep].tolist(), over[keep].tolist(), strict=True):
            key = (min(b1, b2), max(b1, b2))
            out[key] = max(out.get(key, 0.0), o)
        return out

    def contacts_qpos(self, qpos: FloatArray) -> dict[tuple[int, int], float]:
        """Body pairs (ids) in contact at the full ``qpos`` of the robot's model -> overlap (m)."""
        return self._pairs(np.asarray(qpos, dtype=np.float64))

    def contacts(self, q: FloatArray) -> dict[tuple[int, int], float]:
        """Body pairs in contact at joint angles ``q`` (n,) rad, the root at the origin."""
        return self._pairs(self.robot.qpos(np.asarray(q, dtype=np.float64)))

    def names(self, pairs: dict[tuple[int, int], float]) -> dict[tuple[int, int], tuple[str, str]]:
        return {p: (self._body_name(p[0]), self._body_name(p[1])) for p in pairs}

    def log_qpos(self, log: SelfCollisionLog, t: float, qpos: FloatArray) -> None:
        """Add the contacts at ``qpos`` at time ``t`` to ``log``."""
        pairs = self.contacts_qpos(qpos)
        log.add(t, pairs, self.names(pairs))


def self_collisions_kinematic(q: FloatArray, t: FloatArray, robot: Any, depth_m: float = DEPTH_M) -> SelfCollisionLog:
    """Self-collisions of the commanded poses ``q`` (T, n) at times ``t`` (T,) s, without physics."""
    det = SelfCollisionDetector(robot, depth_m)
    log = SelfCollisionLog()
    for k in range(len(t)):
        pairs = det.contacts(q[k])
        log.add(float(t[k]), pairs, det.names(pairs))
    return log.finish()
