"""Benchmarks: the closed-form pipeline against the optimization approach and the floors, on real recordings.

What one :func:`run` measures, for each robot, on the same frames (the tracked frames of MSRC-12 recordings):

- ``pipeline``: the full per-frame cost of :meth:`kinemimic.pipeline.Pipeline.step` (retarget, filters,
  balance) streaming one skeleton at a time, p50 and p99 in ms;
- ``batch``: :meth:`Pipeline.run` over whole recordings, frames per second;
- ``baseline``: the GMR-style differential IK of :mod:`kinemimic.bench.baseline` (mink + daqp), ms per frame and its
  fidelity with the same metric;
- ``floor_ms``: :func:`numpy_floor_frame`, the unavoidable work of one frame in numpy (body frame, 8 segment
  directions, one ``arctan2`` per joint);
- ``fidelity_deg``: :func:`kinemimic.bench.metrics.fidelity` of kinemimic's retargeting (clamped to the limits; the
  full pipeline's output, with its smoothing and balance, as ``kinemimic_pipeline``) and of the baseline, and
  the structural floor (:class:`StructuralFloor`): the best any pose of the robot's limbs within its limits
  can do, found per frame by optimization on an even subsample of the frames.

Fidelity means are over the eight limb segments (upper arms, forearms, thighs, shanks), the ones all three
approaches address; ``per_segment`` also lists the trunk and head where kinemimic and the baseline have them.

The run is deterministic in what it computes; its timings depend on the machine and what else runs on it.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from kinemimic.bench.metrics import GROUPS, fidelity, human_segments
from kinemimic.errors import ConfigError, RobotProfileError
from kinemimic.robot.model import RobotModel
from kinemimic.shared import shared_dir
from kinemimic.skeleton import Joint, SkeletonSequence

FloatArray = NDArray[np.float64]

#: The limb segments every approach addresses, and their groups.
LIMB_SEGMENTS: tuple[str, ...] = (
    "l_upper_arm",
    "r_upper_arm",
    "l_forearm",
    "r_forearm",
    "l_thigh",
    "r_thigh",
    "l_shank",
    "r_shank",
)
LIMB_GROUPS: tuple[str, ...] = ("upper_arm", "forearm", "thigh", "shank")

#: The targets kinemimic is held to against the baseline, checked (not asserted) by :func:`goals`.
GOAL_SPEEDUP = 10.0
GOAL_FLOOR_RATIO = 3.0
GOAL_BATCH_SPEEDUP = 300.0
GOAL_FIDELITY_GAP_DEG = 2.0


# ------------------------------------------------------------------------------------------------------------
# Loading a robot.


def load_robot(name_or_path: str | os.PathLike[str], mjcf: str | os.PathLike[str] | None = None) -> RobotModel:
    """:meth:`RobotModel.load`, which finds the MJCF (the shared models folder among other places) and adds
    the profile's ``[add_sites]`` itself; kept as the benchmark's entry point. ``mjcf`` replaces the profile's
    MJCF."""
    return RobotModel.load(name_or_path, mjcf=mjcf)


# ------------------------------------------------------------------------------------------------------------
# The floors.


_HIP_CENTER, _SHOULDER_CENTER = int(Joint.HIP_CENTER), int(Joint.SHOULDER_CENTER)
_HIP_LEFT, _HIP_RIGHT = int(Joint.HIP_LEFT), int(Joint.HIP_RIGHT)


def numpy_floor_frame(
    p_cam: FloatArray, seg_from: NDArray[np.intp], seg_to: NDArray[np.intp], comp: NDArray[np.intp]
) -> FloatArray:
    """The unavoidable work of one frame, in as few numpy calls as it takes: the hip frame of skeleton
    ``p_cam`` (20, 3), the 8 limb segment directions in it, and one ``arctan2`` per joint over pairs of their
    components (``comp`` (n, 2, 2): for each joint, (segment, axis) of the numerator and of the denominator).
    Returns (n,) angles; what they mean does not matter, their cost does."""
    z = p_cam[_SHOULDER_CENTER] - p_cam[_HIP_CENTER]
    y = p_cam[_HIP_LEFT] - p_cam[_HIP_RIGHT]
    z = z / np.sqrt(z @ z)
    y = y - (y @ z) * z
    y = y / np.sqrt(y @ y)
    R = np.array(
        [
            [y[1] * z[2] - y[2] * z[1], y[0], z[0]],
            [y[2] * z[0] - y[0] * z[2], y[1], z[1]],
            [y[0] * z[1] - y[1] * z[0], y[2], z[2]],
        ]
    )
    s = (p_cam[seg_to] - p_cam[seg_from]) @ R
    s = s / np.sqrt((s * s).sum(axis=1))[:, None]
    return np.arctan2(s[comp[:, 0, 0], comp[:, 0, 1]], s[comp[:, 1, 0], comp[:, 1, 1]])


def numpy_floor_args(n_joints: int) -> tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.intp]]:
    """The index arrays :func:`numpy_floor_frame` takes for a robot with ``n_joints`` joints."""
    pairs = [
        (Joint.SHOULDER_LEFT, Joint.ELBOW_LEFT),
        (Joint.ELBOW_LEFT, Joint.WRIST_LEFT),
        (Joint.SHOULDER_RIGHT, Joint.ELBOW_RIGHT),
        (Joint.ELBOW_RIGHT, Joint.WRIST_RIGHT),
        (Joint.HIP_LEFT, Joint.KNEE_LEFT),
        (Joint.KNEE_LEFT, Joint.ANKLE_LEFT),
        (Joint.HIP_RIGHT, Joint.KNEE_RIGHT),
        (Joint.KNEE_RIGHT, Joint.ANKLE_RIGHT),
    ]
    a = np.array([int(p[0]) for p in pairs], dtype=np.intp)
    b = np.array([int(p[1]) for p in pairs], dtype=np.intp)
    k = np.arange(n_joints)
    comp = np.stack([np.stack([k % 8, k % 3], -1), np.stack([(k + 3) % 8, (k + 1) % 3], -1)], 1).astype(np.intp)
    return a, b, comp


@dataclass(frozen=True)
class _Chain:
    """One limb of the robot for the floor: its two metric segments, the command joints that move them
    (proximal first, with their limits and rest anchors and axes), and for each of its three points (start,
    middle, end) the rest position and the variables (indices into ``joints``) that move it, distal first."""

    segments: tuple[str, str]
    joints: NDArray[np.intp]
    lower: FloatArray
    upper: FloatArray
    rest: tuple[FloatArray, FloatArray, FloatArray]
    moved_by: tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.intp]]
    anchor: FloatArray  # (d, 3)
    axis: FloatArray  # (d, 3)
    skew_t: FloatArray  # (d, 3, 3): v @ skew_t[j] is axis[j] x v


def _skew(w: FloatArray) -> FloatArray:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


class StructuralFloor:
    """The best fidelity any pose of a robot's limbs can reach, per frame and limb, found by optimization.

    For each limb (arm: upper arm + forearm; leg: thigh + shank) the variables are the limb's own joints
    (every joint that moves it, less the trunk roll), within the profile's limits. The trunk roll, which
    moves both arms and is scored as a segment of its own, is held at the angle that matches the operator's
    shoulder line best (within its limits): letting each arm turn the trunk its own way would bound no pose
    the robot can take (the looser bound is ``free_trunk=True``). The objective is the metric's own: the sum
    of the two segments' angles (deg) between the robot's direction in the pelvis frame and the human's in the
    hip frame, the robot's forward kinematics by products of exponentials from its rest geometry. A dense grid
    over the limb's joints (``grid_size`` points) gives the ``refine`` best starting points; they, and any
    poses passed in (kinemimic's and the baseline's solutions, so the floor is never above either), are
    refined by a bounded pattern search (every neighbour on a shrinking lattice, vectorised over frames) down
    to ``tol_rad``.
    """

    def __init__(
        self,
        robot: RobotModel,
        grid_size: int = 20000,
        refine: int = 2,
        tol_rad: float = 5e-4,
        free_trunk: bool = False,
    ) -> None:
        self.robot = robot
        self.grid_size = grid_size
        self.refine = refine
        self.tol_rad = tol_rad
        m = robot.model
        rest = robot.rest
        depth = np.zeros(m.nbody, dtype=np.int64)
        for b in range(1, m.nbody):
            depth[b] = depth[m.body_parentid[b]] + 1
        jbody = m.jnt_bodyid[robot.joint_ids]
        jid = robot.joint_ids

        def ancestors(body: int) -> set[int]:
            out = {body}
            while body > 0:
                body = int(m.body_parentid[body])
                out.add(body)
            return out

        def point(kind: str, key: str) -> tuple[FloatArray, set[int]]:
            """Rest position of a point and the command joints that move it."""
            if kind == "joint":
                k = robot.roles[key]
                b = int(jbody[k])
                # a joint does not move its own anchor, nor do the joints after it in its body
                moving = {
                    i
                    for i in range(robot.n)
                    if int(jbody[i]) in ancestors(b) - {b} or (int(jbody[i]) == b and int(jid[i]) < int(jid[k]))
                }
                return np.array(rest.anchor[k]), moving
            b = int(m.site_bodyid[robot.sites[key]])
            return np.array(rest.site[key]), {i for i in range(robot.n) if int(jbody[i]) in ancestors(b)}

        self.trunk = robot.role("trunk_roll")
        held = set() if free_trunk or self.trunk is None else {self.trunk}
        self.chains: list[_Chain] = []
        for s in ("l", "r"):
            for segs, pts in (
                (
                    (f"{s}_upper_arm", f"{s}_forearm"),
                    (("joint", f"{s}_shoulder_roll"), ("joint", f"{s}_elbow"), ("site", f"{s}_hand")),
                ),
                (
                    (f"{s}_thigh", f"{s}_shank"),
                    (("joint", f"{s}_hip_pitch"), ("joint", f"{s}_knee"), ("joint", f"{s}_ankle_pitch")),
                ),
            ):
                located = [point(k, key) for k, key in pts]
                joints = sorted(
                    set().union(*(mv for _, mv in located)) - held, key=lambda i: (int(depth[jbody[i]]), int(jid[i]))
                )
                pos = {j: k for k, j in enumerate(joints)}
                moved_by = tuple(
                    np.array([pos[j] for j in reversed(joints) if j in mv], dtype=np.intp) for _, mv in located
                )
                jj = np.array(joints, dtype=np.intp)
                self.chains.append(
                    _Chain(
                        segments=segs,
                        joints=jj,
                        lower=np.array(robot.lower_rad[jj]),
                        upper=np.array(robot.upper_rad[jj]),
                        rest=(located[0][0], located[1][0], located[2][0]),
                        moved_by=moved_by,  # type: ignore[arg-type]
                        anchor=np.array(rest.anchor[jj]),
                        axis=np.array(rest.axis[jj]),
                        skew_t=np.stack([_skew(w).T for w in rest.axis[jj]]),
                    )
                )

    @staticmethod
    def directions(c: _Chain, X: FloatArray) -> FloatArray:
        """Unit directions (..., 2, 3) of the limb's two segments in the robot frame for variables ``X``
        (..., d): forward kinematics by products of exponentials from the rest geometry."""
        cos, sin = np.cos(X), np.sin(X)
        pts = []
        for p0, mv in zip(c.rest, c.moved_by, strict=True):
            p = np.broadcast_to(p0, (*X.shape[:-1], 3))
            for j in mv:
                w, a = c.axis[j], c.anchor[j]
                v = p - a
                ct, st = cos[..., j : j + 1], sin[..., j : j + 1]
                p = a + v * ct + (v @ c.skew_t[j]) * st + (v @ w)[..., None] * w * (1.0 - ct)
            pts.append(p)
        d = np.stack([pts[1] - pts[0], pts[2] - pts[1]], axis=-2)
        return d / np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-12)

    @classmethod
    def pair_errors(cls, c: _Chain, X: FloatArray, h: FloatArray) -> FloatArray:
        """The two segment angle errors (..., 2) deg for variables ``X`` (..., d) against human directions
        ``h`` (..., 2, 3) (broadcast)."""
        cosang = np.sum(cls.directions(c, X) * h, axis=-1)
        return np.degrees(np.arccos(np.clip(cosang, -1.0, 1.0)))

    def _grid(self, c: _Chain) -> tuple[FloatArray, FloatArray]:
        d = len(c.joints)
        k = max(3, int(np.floor(self.grid_size ** (1.0 / d))))
        axes = [np.linspace(lo, hi, k) for lo, hi in zip(c.lower, c.upper, strict=True)]
        grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, d)
        return grid, (c.upper - c.lower) / (k - 1)

    def errors_deg(
        self, p_cam: FloatArray, starts: Sequence[FloatArray] = (), mode: str = "show", chunk: int = 16
    ) -> dict[str, FloatArray]:
        """Per frame, the floor's per-segment errors (deg) for skeletons ``p_cam`` (T, 20, 3): the limb's two
        segments at the pose that minimises their sum. ``starts``: poses (T, n) to refine from as well."""
        H = human_segments(np.asarray(p_cam), mode)
        T = len(p_cam)
        trunk_R = self.trunk_rotations(H["trunk"])
        out = {s: np.empty(T) for c in self.chains for s in c.segments}
        for c in self.chains:
            grid, step0 = self._grid(c)
            gdir = self.directions(c, grid)  # (G, 2, 3), the same for every frame
            h_all = self.targets(c, H, trunk_R)
            for t0 in range(0, T, chunk):
                h = h_all[t0 : t0 + chunk]
                cosang = np.einsum("gki,tki->tgk", gdir, h)
                e = np.degrees(np.arccos(np.clip(cosang, -1.0, 1.0))).sum(-1)  # (t, G)
                best = np.argsort(e, axis=1)[:, : self.refine]
                x0 = [grid[best]]  # (t, refine, d)
                for s_ in starts:
                    x0.append(np.clip(np.asarray(s_)[t0 : t0 + chunk, c.joints], c.lower, c.upper)[:, None])
                x = self._pattern_search(c, np.concatenate(x0, axis=1), h, step0)
                f = self.pair_errors(c, x, h[:, None])  # (t, S, 2)
                k = np.argmin(f.sum(-1), axis=1)
                pick = f[np.arange(len(h)), k]
                out[c.segments[0]][t0 : t0 + chunk] = pick[:, 0]
                out[c.segments[1]][t0 : t0 + chunk] = pick[:, 1]
        return out

    def targets(self, c: _Chain, H: dict[str, FloatArray], trunk_R: FloatArray | None) -> FloatArray:
        """The human directions (T, 2, 3) limb ``c``'s own joints must reach: the metric's, and for an arm
        expressed in the frame of the held trunk roll (``trunk_R`` from :meth:`trunk_rotations`)."""
        h = np.stack([H[c.segments[0]], H[c.segments[1]]], axis=1)
        if trunk_R is not None and c.segments[0].endswith("upper_arm"):
            h = np.einsum("tji,tkj->tki", trunk_R, h)
        return h

    def trunk_rotations(self, sl: FloatArray) -> FloatArray | None:
        """Per frame (T, 3, 3), the rotation of the trunk roll held at the angle that best matches the
        operator's shoulder line ``sl`` (T, 3) (None when the trunk roll is a variable or the robot has none)."""
        if self.trunk is None or any(self.trunk in c.joints for c in self.chains):
            return None
        r = self.robot
        w = np.asarray(r.rest.axis[self.trunk], dtype=np.float64)
        a = r.rest.anchor[r.roles["l_shoulder_pitch"]] - r.rest.anchor[r.roles["r_shoulder_pitch"]]
        a = a - w * (a @ w)
        b = sl - np.outer(sl @ w, w)
        ang = np.arctan2(np.cross(a, b) @ w, b @ a)
        ang = np.clip(ang, r.lower_rad[self.trunk], r.upper_rad[self.trunk])
        c, s_ = np.cos(ang)[:, None, None], np.sin(ang)[:, None, None]
        K = _skew(w)
        return np.eye(3) + s_ * K + (1 - c) * (K @ K)

    def _pattern_search(self, c: _Chain, x: FloatArray, h: FloatArray, step0: FloatArray) -> FloatArray:
        """Bounded pattern search from ``x`` (t, S, d), all frames and starts at once: move to the best of
        the 3**d - 1 lattice neighbours while that improves, else halve the lattice, down to ``tol_rad``."""
        t, S, d = x.shape
        offs = np.stack(np.meshgrid(*([np.array([-1.0, 0.0, 1.0])] * d), indexing="ij"), -1).reshape(-1, d)
        offs = offs[np.any(offs != 0, axis=1)]
        X = x.reshape(t * S, d).copy()
        Hh = np.repeat(h, S, axis=0)  # (t*S, 2, 3)
        F = self.pair_errors(c, X, Hh).sum(-1)
        scale = np.full(t * S, 0.5)
        active = np.arange(t * S)
        while active.size:
            st = scale[active, None, None] * step0  # (A, 1, d)
            cand = np.clip(X[active, None, :] + st * offs, c.lower, c.upper)  # (A, N, d)
            fc = self.pair_errors(c, cand, Hh[active, None]).sum(-1)
            k = np.argmin(fc, axis=1)
            fbest = fc[np.arange(active.size), k]
            better = fbest < F[active] - 1e-9
            moved = active[better]
            X[moved] = cand[np.flatnonzero(better), k[better]]
            F[moved] = fbest[better]
            stay = active[~better]
            scale[stay] *= 0.5
            active = active[(scale[active] * step0.max()) > self.tol_rad]
        return X.reshape(t, S, d)


# ------------------------------------------------------------------------------------------------------------
# The run.


@dataclass(frozen=True)
class BenchSettings:
    """What one run measures.

    ``robots``: shipped names or profile paths; ``optional``: robots skipped (with the reason in the result)
    rather than failing when their MJCF is not found; ``files``: how many recordings (sorted by name; None:
    all); ``max_frames``: tracked frames kept per recording (None: all); ``floor_frames``: frames of the
    structural floor's subsample, evenly spaced over all frames; ``data_dir``: the MSRC-12 folder (default the
    shared data's); ``loop_seconds``: how long the live loop runs for its jitter (0: not measured); ``filter``:
    the smoother preset of the delivered motion measured (``FilterSettings.preset``).
    """

    robots: tuple[str, ...] = ("mbot", "op3")
    optional: tuple[str, ...] = ("op3",)
    files: int | None = None
    max_frames: int | None = None
    floor_frames: int = 400
    data_dir: Path | None = None
    loop_seconds: float = 10.0
    filter: str = "paper"

    @classmethod
    def quick(cls, **kw: Any) -> BenchSettings:
        """A run that finishes in well under a minute: 2 recordings, 150 frames each, 24 floor frames."""
        base = cls(files=2, max_frames=150, floor_frames=24, loop_seconds=2.0)
        return replace(base, **kw)


def recordings(settings: BenchSettings) -> list[tuple[str, SkeletonSequence]]:
    """The tracked frames of the MSRC-12 recordings the settings select, as (file name, sequence)."""
    from kinemimic.sources import load

    d = settings.data_dir
    if d is None:
        sd = shared_dir()
        d = sd / "data" / "msrc12" if sd is not None else None
    if d is None or not Path(d).is_dir():
        raise ConfigError("no recordings: give --data DIR (MSRC-12 .csv files) or set KINEMIMIC_SHARED")
    paths = sorted(Path(d).glob("*.csv"))
    if settings.files is not None:
        if settings.files < 1:
            raise ConfigError(f"--files {settings.files}: must be at least 1")
        paths = paths[: settings.files]
    if not paths:
        raise ConfigError(f"no recordings: {d} holds no MSRC-12 .csv file")
    out = []
    for p in paths:
        seq = load(p).only_tracked()
        if settings.max_frames is not None:
            seq = seq.slice(0, min(len(seq), settings.max_frames))
        if len(seq):
            out.append((p.name, seq))
    return out


def _ms(a: Sequence[float] | FloatArray, q: float) -> float:
    return float(np.percentile(np.asarray(a) * 1e3, q))


def _fidelity_summary(errors: dict[str, FloatArray]) -> dict[str, Any]:
    """Mean over the eight limb segments, and per segment group (the limbs, then trunk and head if any)."""
    limbs = [errors[s] for s in LIMB_SEGMENTS if s in errors]
    per: dict[str, float] = {}
    for g, segs in GROUPS.items():
        vals = [errors[s] for s in segs if s in errors]
        if vals:
            per[g] = round(float(np.mean(np.concatenate(vals))), 2)
    return {"mean": round(float(np.mean(np.concatenate(limbs))), 2), "per_segment": per}


def bench_robot(
    robot: RobotModel,
    seqs: Sequence[tuple[str, SkeletonSequence]],
    floor_frames: int = 400,
    log: Callable[[str], None] | None = None,
    filter: str = "paper",
) -> dict[str, Any]:
    """Every measurement of one robot on ``seqs`` (see the module docstring)."""
    from kinemimic.bench.baseline import BaselineSettings, MinkBaseline
    from kinemimic.pipeline import Pipeline, PipelineSettings
    from kinemimic.retarget.solver import Retargeter

    say = log or (lambda _m: None)
    P_all = [np.asarray(seq.positions) for _, seq in seqs]
    n_frames = sum(len(p) for p in P_all)

    # the full pipeline, streaming one frame at a time (a short warm-up first, not counted)
    pipe = Pipeline(robot)
    for sk in seqs[0][1].slice(0, 30):
        pipe.step(sk)
    stream_s: list[float] = []
    clock = time.perf_counter
    for _, seq in seqs:
        pipe.reset()
        for sk in seq:
            t0 = clock()
            pipe.step(sk)
            stream_s.append(clock() - t0)
    say(f"{robot.name}: pipeline streaming {_ms(stream_s, 50):.3f} ms p50")

    # the same pipeline in batch, whole recordings (after a warm-up run long enough for the parallel driver,
    # so a first compile is not counted)
    pipe.run(seqs[0][1].slice(0, 2 * pipe.parallel_from))
    batch_s = 0.0
    for _, seq in seqs:
        t0 = clock()
        pipe.run(seq)
        batch_s += clock() - t0
    say(f"{robot.name}: batch {n_frames / batch_s:,.0f} frames/s")

    # the baseline
    bl_settings = BaselineSettings()
    baseline = MinkBaseline(robot, bl_settings)
    bl_q, bl_s = [], []
    for P in P_all:
        q, dt = baseline.run(P)
        bl_q.append(q)
        bl_s.append(dt)
    bl_dt = np.concatenate(bl_s)
    its = np.asarray(baseline.iterations)
    say(f"{robot.name}: baseline {_ms(bl_dt, 50):.3f} ms p50")

    # the numpy floor
    a, b, comp = numpy_floor_args(robot.n)
    floor_s = []
    for P in P_all:
        for p in P:
            t0 = clock()
            numpy_floor_frame(p, a, b, comp)
            floor_s.append(clock() - t0)

    # fidelity: kinemimic's retargeting (clamped to the limits), the full pipeline's output, the baseline
    rt = Retargeter(robot, PipelineSettings().retarget)
    kin_q = [robot.clip(rt.solve(P).q) for P in P_all]
    pipe_q = [pipe.run(seq).motion.q - pipe.calibration for _, seq in seqs]
    P_cat = np.concatenate(P_all)
    kin_err = fidelity(robot, P_cat, np.concatenate(kin_q)).errors_deg
    pipe_err = fidelity(robot, P_cat, np.concatenate(pipe_q)).errors_deg
    bl_err = fidelity(robot, P_cat, np.concatenate(bl_q)).errors_deg

    # the structural floor on an even subsample, refined from kinemimic's and the baseline's poses too
    k = min(max(floor_frames, 1), n_frames)
    sub = np.unique(np.linspace(0, n_frames - 1, k).round().astype(np.int64))
    t0 = clock()
    floor_err = StructuralFloor(robot).errors_deg(
        P_cat[sub], starts=[np.concatenate(kin_q)[sub], np.concatenate(bl_q)[sub]]
    )
    floor_time = clock() - t0
    say(f"{robot.name}: structural floor on {len(sub)} frames in {floor_time:.1f} s")

    p50, bl50 = _ms(stream_s, 50), _ms(bl_dt, 50)
    batch_fps = n_frames / batch_s
    baseline_fps = n_frames / float(bl_dt.sum())
    sub_of = {k_: {s: v[sub] for s, v in e.items()} for k_, e in (("kinemimic", kin_err), ("baseline", bl_err))}
    deliv = delivered_motion(robot, seqs, bl_q, filter)
    say(f"{robot.name}: delivered fidelity {deliv['kinemimic']['fidelity_deg']['mean']} deg, baseline "
        f"{deliv['baseline']['fidelity_deg']['mean']} deg")  # fmt: skip
    return {
        "robot": robot.name,
        "frames": n_frames,
        "recordings": len(seqs),
        "pipeline_ms_p50": round(p50, 4),
        "pipeline_ms_p99": round(_ms(stream_s, 99), 4),
        "batch_frames_per_s": round(batch_fps, 1),
        "baseline_ms_p50": round(bl50, 4),
        "baseline_ms_p95": round(_ms(bl_dt, 95), 4),
        "baseline_ms_p99": round(_ms(bl_dt, 99), 4),
        "baseline_frames_per_s": round(baseline_fps, 1),
        "baseline_iterations": {
            "mean": round(float(its.mean()), 2),
            "one": round(float(np.mean(its == 1)), 3),
            "max_hit": round(float(np.mean(its >= bl_settings.max_iterations)), 3),
        },
        "floor_ms_p50": round(_ms(floor_s, 50), 4),
        "floor_ms_p99": round(_ms(floor_s, 99), 4),
        "speedup": round(bl50 / p50, 3),
        "pipeline_over_floor": round(p50 / _ms(floor_s, 50), 2),
        "batch_speedup": round(batch_fps / baseline_fps, 1),
        "fidelity_deg": {
            "kinemimic": _fidelity_summary(kin_err),
            "kinemimic_pipeline": _fidelity_summary(pipe_err),
            "baseline": _fidelity_summary(bl_err),
            "floor": _fidelity_summary(floor_err),
            "floor_frames": int(len(sub)),
            "on_floor_frames": {k_: _fidelity_summary(v) for k_, v in sub_of.items()},
        },
        "baseline_settings": {k_: getattr(bl_settings, k_) for k_ in bl_settings.__dataclass_fields__},
        "delivered": deliv,
    }


def delivered_motion(
    robot: RobotModel,
    seqs: Sequence[tuple[str, SkeletonSequence]],
    baseline_q: Sequence[FloatArray],
    filter: str = "paper",
    stream_rate_hz: float = 50.0,
) -> dict[str, Any]:
    """What reaches the robot, on the same frames: kinemimic's every stage with balance on
    (``Pipeline(robot).run(seq).motion.q``, the smoother ``filter``), the baseline's angles ``baseline_q``
    per recording, and ``baseline_servo``: those angles as servos bound to the profile's joint speeds follow
    them (each joint at most its ``max_velocity`` toward the frame's target; the baseline's own velocity limit
    bounds each of its iterations, not the frame). Each is measured by
    :func:`kinemimic.bench.metrics.delivered` (fidelity, smoothness, lag; the live filters' delay on a 1 Hz
    sinusoid at ``stream_rate_hz``, offline ones at the recordings' rate); ``goals`` compares kinemimic's
    with the baseline's (:func:`delivered_goals`)."""
    from kinemimic.bench.metrics import delivered, filter_delay_ms
    from kinemimic.filters import VelocityLimit
    from kinemimic.pipeline import Pipeline, PipelineSettings

    s = PipelineSettings()
    s = replace(s, filters=replace(s.filters, preset=filter))
    pipe = Pipeline(robot, s)
    rate = stream_rate_hz if filter != "zero_phase" else float(np.median([seq.fps for _, seq in seqs]))
    kin = [(np.asarray(seq.positions), pipe.run(seq).motion.q, np.asarray(seq.t)) for _, seq in seqs]
    base = [(np.asarray(seq.positions), q, np.asarray(seq.t)) for (_, seq), q in zip(seqs, baseline_q, strict=True)]
    servo = []
    for p, q, t in base:
        vl = VelocityLimit(robot.max_velocity_rad_s)
        vl.reset(q[0], float(t[0]))
        servo.append((p, vl.run(q, t)[0], t))
    out = {
        "filter": filter,
        "kinemimic": delivered(robot, kin, sinusoid_ms=filter_delay_ms(robot, s.filters, rate)),
        "baseline": delivered(robot, base),
        "baseline_servo": delivered(robot, servo),
    }
    out["kinemimic"]["sinusoid_rate_hz"] = rate
    out["goals"] = delivered_goals(out, offline=filter == "zero_phase")
    return out


#: the delivered motion's targets: RMS joint acceleration at most this fraction of the baseline's; lag at
#: most these (ms) live, and none offline beyond a frame's rounding
GOAL_ACC_RATIO = 0.5
GOAL_LAG_LIVE_MS = {"arms": 50.0, "legs": 150.0}
GOAL_LAG_OFFLINE_MS = 5.0


def delivered_goals(d: dict[str, Any], offline: bool) -> dict[str, dict[str, Any]]:
    """The delivered motion's targets for one robot's :func:`delivered_motion` result ``d``: limb fidelity at
    least the baseline's (and the servo-bound baseline's), RMS acceleration of arms and legs at most
    :data:`GOAL_ACC_RATIO` of the baseline's, the lag behind the operator (cross-correlation) within
    :data:`GOAL_LAG_LIVE_MS` live or :data:`GOAL_LAG_OFFLINE_MS` for an ``offline`` smoother. Each: value,
    goal, met."""
    k, b = d["kinemimic"], d["baseline"]
    kf = k["fidelity_deg"]["limb_mean"]
    out: dict[str, tuple[Any, str, bool]] = {}
    for who in ("baseline", "baseline_servo"):
        bf = d[who]["fidelity_deg"]["limb_mean"]
        out[f"fidelity_vs_{who}"] = (round(kf - bf, 2), "<= 0", kf <= bf)
    for g in ("arms", "legs"):
        ka, ba = k["smoothness"].get(g), b["smoothness"].get(g)
        if ka and ba and ba["acc_rms_deg_s2"] > 0:
            r = ka["acc_rms_deg_s2"] / ba["acc_rms_deg_s2"]
            out[f"acc_{g}_vs_baseline"] = (round(r, 3), f"<= {GOAL_ACC_RATIO:g}", r <= GOAL_ACC_RATIO)
        lag = k["lag_ms"].get(g, {}).get("xcorr")
        if lag is not None:
            lim = GOAL_LAG_OFFLINE_MS if offline else GOAL_LAG_LIVE_MS[g]
            out[f"lag_{g}_ms"] = (lag, f"<= {lim:g}", lag <= lim)
    return {key: {"value": v, "goal": g_, "met": bool(m)} for key, (v, g_, m) in out.items()}


def goals(r: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """The targets for one robot's result: each with its value, target and whether it is met."""
    fd = r["fidelity_deg"]
    kin_sub = fd["on_floor_frames"]["kinemimic"]["mean"]
    out = {
        "speedup": (r["speedup"], f">= {GOAL_SPEEDUP:g}", r["speedup"] >= GOAL_SPEEDUP),
        "pipeline_over_floor": (
            r["pipeline_over_floor"],
            f"<= {GOAL_FLOOR_RATIO:g}",
            r["pipeline_over_floor"] <= GOAL_FLOOR_RATIO,
        ),
        "batch_speedup": (
            r["batch_speedup"],
            f">= {GOAL_BATCH_SPEEDUP:g}",
            r["batch_speedup"] >= GOAL_BATCH_SPEEDUP,
        ),
        "fidelity_vs_baseline": (
            round(fd["kinemimic"]["mean"] - fd["baseline"]["mean"], 2),
            "<= 0",
            fd["kinemimic"]["mean"] <= fd["baseline"]["mean"],
        ),
        "fidelity_vs_floor": (
            round(kin_sub - fd["floor"]["mean"], 2),
            f"<= {GOAL_FIDELITY_GAP_DEG:g}",
            kin_sub - fd["floor"]["mean"] <= GOAL_FIDELITY_GAP_DEG,
        ),
    }
    return {k: {"value": v, "goal": g, "met": bool(m)} for k, (v, g, m) in out.items()}


def bench_loop(robot: RobotModel, seq: SkeletonSequence, seconds: float) -> dict[str, Any]:
    """The live 50 Hz loop for ``seconds`` on the real clock: the runtime with the robot's pipeline, skeletons
    replayed from ``seq`` (looped, at its own rate) by a source thread, commands into a null sink. Tick jitter
    (ms from each absolute deadline), missed ticks and the per-tick compute time."""
    from kinemimic.pipeline import Pipeline
    from kinemimic.runtime import MonotonicClock, NullSink, OperatorSettings, Runtime, RuntimeSettings
    from kinemimic.sources.live import FileSource

    clock = MonotonicClock()
    rt = Runtime(
        Pipeline(robot),
        FileSource(seq, loop=True, clock=clock),
        [NullSink(clock)],
        clock,
        RuntimeSettings(operator=OperatorSettings(policy="first")),
    )
    rt.run(duration_s=seconds)
    st = rt.stats()
    return {
        "seconds": seconds,
        "ticks": st["ticks"],
        "missed_ticks": st["missed_ticks"],
        "jitter_ms_p50": st["jitter_ms"]["p50"],
        "jitter_ms_p99": st["jitter_ms"]["p99"],
        "compute_ms_p50": st["compute_ms"]["p50"],
        "compute_ms_p99": st["compute_ms"]["p99"],
        "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
    }


def run(settings: BenchSettings | None = None, log: Callable[[str], None] | None = None) -> dict[str, Any]:
    """One benchmark run over every robot of ``settings``: a JSON-ready dict."""
    import platform

    s = settings or BenchSettings()
    seqs = recordings(s)
    result: dict[str, Any] = {
        "format_version": 1,
        "machine": {
            "cpus": os.cpu_count(),
            "python": platform.python_version(),
            "numpy": np.__version__,
            "mujoco": mujoco.__version__,
            "platform": platform.platform(),
        },
        "recordings": [name for name, _ in seqs],
        "frames": sum(len(q) for _, q in seqs),
        "robots": {},
        "skipped": {},
    }
    for name in s.robots:
        try:
            robot = load_robot(name)
        except RobotProfileError as exc:
            if name in s.optional:
                result["skipped"][name] = str(exc)
                if log:
                    log(f"{name}: skipped ({exc})")
                continue
            raise
        r = bench_robot(robot, seqs, s.floor_frames, log, s.filter)
        r["goals"] = goals(r)
        result["robots"][robot.name] = r
        if s.loop_seconds > 0 and "loop" not in result:
            result["loop"] = {"robot": robot.name, **bench_loop(robot, seqs[0][1], s.loop_seconds)}
            if log:
                j = result["loop"]
                log(f"{robot.name}: live loop {j['ticks']} ticks, jitter p99 {j['jitter_ms_p99']} ms")
    return result


def format_table(result: dict[str, Any]) -> str:
    """The result as a plain-text table for the terminal."""
    robots = list(result["robots"].values())
    lines = [
        f"{result['frames']} frames from {len(result['recordings'])} MSRC-12 recordings; "
        f"{result['machine']['cpus']} CPUs"
    ]
    if not robots:
        return "\n".join([*lines, "no robot measured"])
    rows = [
        (
            "pipeline (stream) ms p50 / p99",
            lambda r: f"{r['pipeline_ms_p50']:.3f} / {r['pipeline_ms_p99']:.3f}",
        ),
        ("batch frames/s", lambda r: f"{r['batch_frames_per_s']:,.0f}"),
        ("baseline ms p50 / p99", lambda r: f"{r['baseline_ms_p50']:.3f} / {r['baseline_ms_p99']:.3f}"),
        ("numpy floor ms p50", lambda r: f"{r['floor_ms_p50']:.4f}"),
        ("speedup (stream) / batch", lambda r: f"{r['speedup']:.2f} / {r['batch_speedup']:,.0f}"),
        ("pipeline / numpy floor", lambda r: f"{r['pipeline_over_floor']:.1f}x"),
    ]
    w = 34
    lines.append(f"{'':{w}}" + "".join(f"{r['robot']:>22}" for r in robots))
    for label, fmt in rows:
        lines.append(f"{label:{w}}" + "".join(f"{fmt(r):>22}" for r in robots))
    lines.append("fidelity (deg, limb mean; kinemimic / baseline / floor*)")
    for g in ("mean", *LIMB_GROUPS):
        cells = []
        for r in robots:
            fd = r["fidelity_deg"]
            vals = [
                fd[k]["mean"] if g == "mean" else fd[k]["per_segment"].get(g, float("nan"))
                for k in ("kinemimic", "baseline", "floor")
            ]
            cells.append(" / ".join(f"{v:.1f}" for v in vals))
        lines.append(f"  {g:{w - 2}}" + "".join(f"{c:>22}" for c in cells))
    lines.append(f"  * floor on {robots[0]['fidelity_deg']['floor_frames']} evenly spaced frames")
    lines.append("delivered motion (every stage, balance on; kinemimic / baseline)")
    for name, r in result["robots"].items():
        d = r.get("delivered")
        if not d:
            continue
        k, b, bv = d["kinemimic"], d["baseline"], d["baseline_servo"]
        lines.append(
            f"  {name} ({d['filter']}): limb fidelity {k['fidelity_deg']['limb_mean']} / "
            f"{b['fidelity_deg']['limb_mean']} deg (baseline at the servos' speed: {bv['fidelity_deg']['limb_mean']})"
        )
        for g in ("arms", "legs"):
            ks, bs = k["smoothness"].get(g), b["smoothness"].get(g)
            if ks and bs:
                lines.append(f"    {g}: acc RMS {ks['acc_rms_deg_s2']} / {bs['acc_rms_deg_s2']} deg/s^2, "
                             f"lag {k['lag_ms'][g]['xcorr']} / {b['lag_ms'][g]['xcorr']} ms")  # fmt: skip
        for key, gl in d["goals"].items():
            lines.append(f"    {key} ({gl['goal']}): {gl['value']} {'met' if gl['met'] else 'NOT met'}")
    lines.append("goals")
    for key in robots[0]["goals"]:
        cells = []
        for r in robots:
            gl = r["goals"][key]
            cells.append(f"{gl['value']} {'met' if gl['met'] else 'NOT met'}")
        lines.append(f"  {key} ({robots[0]['goals'][key]['goal']})".ljust(w) + "".join(f"{c:>22}" for c in cells))
    if "loop" in result:
        lp = result["loop"]
        lines.append(
            f"live loop ({lp['robot']}, {lp['seconds']:g} s at 50 Hz): {lp['ticks']} ticks,"
            f" {lp['missed_ticks']} missed, jitter p50 {lp['jitter_ms_p50']:.3f} / p99 {lp['jitter_ms_p99']:.2f} ms,"
            f" compute p50 {lp['compute_ms_p50']:.3f} ms"
        )
    for name, why in result["skipped"].items():
        lines.append(f"{name}: skipped: {why}")
    return "\n".join(lines)
