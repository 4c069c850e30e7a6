"""The stages chained — operator's skeleton → retarget → filters → balance → calibration — per sequence
(batch, vectorised over frames) and per frame (streaming, the 50 Hz loop). Both paths run the same code: the
streaming step is the batch path on one frame with the stages' state carried over.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from kinemimic._jit import plain
from kinemimic.balance import Balancer, BalanceResult, BalanceSettings, BalanceState
from kinemimic.errors import ConfigError, InputFormatError
from kinemimic.filters import (
    FILTER_CHOICES,
    PRESETS,
    FilterSettings,
    MovingAverage,
    OneEuro,
    OutlierGate,
    VelocityLimit,
    per_joint,
    window_samples,
    zero_phase,
)
from kinemimic.motion import MODES, JointCommand, Motion
from kinemimic.pipeline import kernel as pipeline_kernel
from kinemimic.retarget.solver import _T_POSE, Retargeter, RetargetSettings
from kinemimic.robot.model import RobotModel
from kinemimic.skeleton import Skeleton, SkeletonSequence

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class PipelineSettings:
    """All stage settings; ``calibration_rad`` maps joint names to constant offsets added last (§6.1)."""

    retarget: RetargetSettings = field(default_factory=RetargetSettings)
    filters: FilterSettings = field(default_factory=FilterSettings)
    balance: BalanceSettings = field(default_factory=BalanceSettings)
    calibration_rad: dict[str, float] = field(default_factory=dict)

    @property
    def mode(self) -> str:
        return self.retarget.mode

    def with_mode(self, mode: str) -> PipelineSettings:
        if mode not in MODES:
            raise ConfigError(f"--mode {mode!r}: choose one of {', '.join(MODES)}")
        return replace(self, retarget=replace(self.retarget, mode=mode))


@dataclass(frozen=True)
class PipelineResult:
    """A processed sequence: the ``motion`` and what happened on the way."""

    motion: Motion
    balance: BalanceResult
    q_unbalanced: FloatArray
    limit_hits: int
    outliers_rejected: int
    ms_per_frame: float
    tracked: NDArray[np.bool_]
    positions_used: FloatArray
    stage_ms: dict[str, float]


class Pipeline:
    """The pipeline for one robot. ``run`` processes a sequence; ``step`` one fresh skeleton; ``hold`` a tick
    with no fresh skeleton."""

    def __init__(
        self, robot: RobotModel, settings: PipelineSettings | None = None, stream_rate_hz: float = 50.0
    ) -> None:
        """``stream_rate_hz``: how often :meth:`step` is called live (the control loop's rate)."""
        self.robot = robot
        self.stream_rate_hz = stream_rate_hz
        self.settings = settings or PipelineSettings()
        if self.settings.filters.preset not in PRESETS:
            raise ConfigError(f"filter preset {self.settings.filters.preset!r}: choose one of {', '.join(PRESETS)}")
        self.retargeter = Retargeter(robot, self.settings.retarget)
        self.balancer = Balancer(robot, self.retargeter, self.settings.balance)
        # the model joints whose anchors the balance stage needs (hip and ankle pitch, both sides)
        self._want = self.balancer.anchor_ids
        cal = np.zeros(robot.n)
        for name, off in self.settings.calibration_rad.items():
            if name not in robot.joint_names:
                raise ConfigError(f"calibration names joint {name!r}, which {robot.name} does not have")
            cal[robot.joint_names.index(name)] = off
        self.calibration = cal
        self._mode = self.settings.mode
        #: time constant (s) of the up estimate: a slow average of the operator's spine direction, so a
        #: tilted sensor does not read as a lifted foot while a bow of a few seconds hardly moves it
        self.up_tau_s = 8.0
        #: sequences at least this long run the stateless stages on every core (``front_frames_parallel``)
        self.parallel_from = 256
        self.reset()
        # load every compiled stage now (a fraction of a second from the cache) rather than on the first frame
        self._process(_T_POSE[None], np.zeros(1))
        self.reset()

    @property
    def mode(self) -> str:
        return self._mode

    @mode.setter
    def mode(self, mode: str) -> None:
        if mode not in MODES:
            raise ConfigError(f"mode {mode!r}: choose one of {', '.join(MODES)}")
        if mode != self._mode:
            # sides swap: the branch memory of each arm no longer applies
            self._branch[:] = -1
        self._mode = mode

    def _leg_mask(self) -> NDArray[np.bool_]:
        legs = np.zeros(self.robot.n, bool)
        for s in ("l", "r"):
            legs[self.retargeter.legs[s].idx] = True
        return legs

    def _trunk_mask(self) -> NDArray[np.bool_]:
        trunk = np.zeros(self.robot.n, bool)
        for role, i in self.robot.roles.items():
            if role.startswith("trunk"):
                trunk[i] = True
        return trunk

    def _front_cfg(self) -> pipeline_kernel.FrontConfig:
        """The front kernel's settings, made once per reset."""
        if self._cfg is None:
            f, r, a, e = self.settings.filters, self.robot, self._avg, self._euro
            self._cfg = pipeline_kernel.FrontConfig(
                float(f.max_joint_speed_m_s), float(f.outlier_margin_m), int(f.persist), self.retargeter.params,
                a.window > 1 and f.preset == "paper", a.windows, r.lower_rad, r.upper_rad, bool(f.velocity_limit),
                self._vel.v_max, float(self.up_tau_s), r.fk_params, self._want, f.preset == "one_euro", e.min_cut,
                e.beta, e.d_cut,
            )  # fmt: skip
            self._cfg_plain = plain(self._cfg)
        return self._cfg

    def reset(self, rate_hz: float | None = None) -> None:
        """Forget every stage's state; ``rate_hz`` the rate of the frames to come (default: the stream's)."""
        f = self.settings.filters
        self._gate = OutlierGate(f.max_joint_speed_m_s, f.outlier_margin_m, f.persist)
        self._avg = MovingAverage(
            window_samples(f, rate_hz or self.stream_rate_hz, self._leg_mask(), self._trunk_mask())
        )
        self._avg.ensure(self.robot.n)
        legs, trunk = self._leg_mask(), self._trunk_mask()
        self._euro = OneEuro(per_joint(f.one_euro_min_hz, legs, trunk, self.robot.n),
                             per_joint(f.one_euro_beta, legs, trunk, self.robot.n), f.one_euro_d_hz)  # fmt: skip
        self._rate_hz = float(rate_hz or self.stream_rate_hz)
        self._cfg: pipeline_kernel.FrontConfig | None = None
        self._one: tuple[pipeline_kernel.FrontOut, pipeline_kernel.BalanceOut] | None = None
        self._zeros_imu = np.zeros((1, 2))
        self._vel = VelocityLimit(self.robot.max_velocity_rad_s)
        self._branch = np.full(2, -1, np.int64)
        self._up_state = np.zeros(pipeline_kernel.UP_STATE_SIZE)
        self._bstate = BalanceState()
        self._last: JointCommand | None = None
        self.limit_hits = 0

    def set_step_rate(self, rate_hz: float) -> None:
        """The rate (Hz) :meth:`step` is called at from now on (a live source slower or faster than the
        ``stream_rate_hz`` assumed): the moving averages' windows re-sized to span the same time, the newest
        samples kept (as many as the new windows hold), so the output carries on; the other stages keep their
        state (they read the frames' own times)."""
        if not rate_hz > 0 or not np.isfinite(rate_hz):
            raise ConfigError(f"step rate {rate_hz!r} Hz: must be a positive number")
        self.stream_rate_hz = float(rate_hz)
        self._rate_hz = float(rate_hz)
        old = self._avg
        new = MovingAverage(window_samples(self.settings.filters, rate_hz, self._leg_mask(), self._trunk_mask()))
        new.ensure(self.robot.n)
        W0, W1 = old.buf.shape[0], new.buf.shape[0]
        m = int(min(old.pos[1], W0, W1))
        slot = int(old.pos[0])
        for k in range(1, m + 1):  # the k-th newest sample
            new.buf[(m - k) % W1] = old.buf[(slot - k) % W0]
        new.pos[:] = (m % W1, m)
        self._avg = new
        self._cfg = None

    # ------------------------------------------------------------------------------------------------ core

    def _buffers(self, T: int, reuse: bool = False) -> tuple[pipeline_kernel.FrontOut, pipeline_kernel.BalanceOut]:
        """The kernel's outputs for T frames (``FrontOut`` and ``BalanceOut``); with ``reuse`` (a
        live step, which copies what it keeps) one frame's are made once and reused."""
        if reuse and self._one is not None:
            return self._one
        n, k = self.robot.n, len(self._want)
        out = pipeline_kernel.FrontOut(
            np.empty((T, 20, 3)), np.empty((T, 20), np.bool_), np.empty((T, n)), np.empty((T, n)),
            np.empty((T, n), np.bool_), np.empty((T, 4)), np.empty((T, 3)), np.empty((T, k, 3)),
        )  # fmt: skip
        bout = pipeline_kernel.BalanceOut(
            np.empty((T, n)), np.empty((T, n)), np.empty(T, np.int8), np.empty(T, np.int8), np.empty((T, 3)),
            *(np.empty(T) for _ in range(5)),
        )  # fmt: skip
        if reuse:
            self._one = (out, bout)
        return out, bout

    def _process(
        self, P: FloatArray, t: FloatArray, imu_rp: FloatArray | None = None, reuse: bool = False
    ) -> tuple[FloatArray, BalanceResult, FloatArray, NDArray[np.bool_], dict[str, float]]:
        c0 = time.perf_counter()
        T = P.shape[0]
        out, bout = self._buffers(T, reuse and T == 1)
        Pg, mask, raw, q, limited, heights, com, anc = out
        on = self.settings.balance.enabled
        has_imu = imu_rp is not None
        imu = np.ascontiguousarray(imu_rp, dtype=np.float64).reshape(T, 2) if has_imu else self._no_imu(T)
        # plain tuples at the compiled call (kinemimic._jit.plain): the kernel rebuilds the named records
        bal_t = (on, imu, has_imu, self._bstate.record, self.balancer.params_plain, self.calibration, tuple(bout))
        front = pipeline_kernel.front_frames_parallel if T >= self.parallel_from else pipeline_kernel.front_frames
        g, a, v = self._gate, self._avg, self._vel
        # in FrontState's order
        state = (g.last_p, g.last_t, g.jumps, self._branch, a.buf, a.pos, v.state_q, v.state_t, self._up_state,
                 self._euro.state, self._euro.state_t)  # fmt: skip
        self._front_cfg()
        if self.settings.filters.preset == "zero_phase":
            g.rejected += self._offline(P, t, front, state, tuple(out), bal_t)
        else:
            g.rejected += front(P, t, self._mode == "mirror", self._cfg_plain, state, tuple(out), bal_t)
        if on:
            bq, cmd, stab, sup, vv, margin, short, alpha, beta, gamma = bout
            bal = BalanceResult(bq, stab, com, sup, vv, margin, short, alpha, beta, gamma)
        else:
            bal = self.balancer.run(q, t, heights, imu_rp, self._bstate)
            cmd = np.clip(bal.q, self.robot.lower_rad, self.robot.upper_rad)
            limited |= cmd != bal.q
            cmd += self.calibration
        c1 = time.perf_counter()
        return cmd, bal, q, limited, {"pipeline": (c1 - c0) * 1e3}

    def _offline(self, P: FloatArray, t: FloatArray, front: Any, state: Any, out: Any, bal_t: Any) -> int:
        """The zero-phase path over a whole recording: the stages up to the retargeting (gate, mirror, branch
        choice, the up estimate) over every frame, then the retargeted angles smoothed forward and backward and
        held within the limits, the velocity limit run forward and backward and the two averaged (the same
        bound, no lag), then per frame the limits, the velocity limit again (nothing left to do but at the
        start), the COM and anchors by forward kinematics, and balance.
        Returns the joints the gate rejected."""
        cfg = self._front_cfg()
        first = plain(cfg._replace(avg_on=False, euro_on=False, vel_on=False))
        rejected = front(P, t, self._mode == "mirror", first, state, out, (False, *bal_t[1:]))
        f = self.settings.filters
        cut = per_joint(f.zero_phase_hz, self._leg_mask(), self._trunk_mask(), self.robot.n)
        Qs = np.clip(zero_phase(out[2], self._rate_hz, cut), self.robot.lower_rad, self.robot.upper_rad)  # raw
        if f.velocity_limit:
            # forward the limit lags a fast move, backward it leads by as much; their mean keeps the bound
            v = self.robot.max_velocity_rad_s
            fwd = VelocityLimit(v).run(Qs, t)[0]
            bwd = VelocityLimit(v).run(Qs[::-1], t[-1] - t[::-1])[0][::-1]
            Qs = 0.5 * (fwd + bwd)
        pipeline_kernel.back_frames(np.ascontiguousarray(Qs), t, self._cfg_plain, state, out, bal_t)
        return int(rejected)

    def _no_imu(self, T: int) -> FloatArray:
        if self._zeros_imu.shape[0] < T:
            self._zeros_imu = np.zeros((T, 2))
        return self._zeros_imu[:T]

    # --------------------------------------------------------------------------------------------- drivers

    def run(self, seq: SkeletonSequence, imu_rp: FloatArray | None = None) -> PipelineResult:
        """Process a whole recording (vectorised over frames). Untracked frames hold the last tracked pose."""
        if len(seq) == 0:
            raise InputFormatError(seq.source.get("path", "<sequence>"), None, "no frames")
        tracked = seq.tracked
        if not tracked.any():
            raise InputFormatError(seq.source.get("path", "<sequence>"), None, "no frame has a tracked body")
        P = np.asarray(seq.positions, dtype=np.float64)
        idx = np.where(tracked, np.arange(len(seq)), -1)
        idx = np.maximum.accumulate(idx)
        idx[idx < 0] = int(np.argmax(tracked))
        P = np.ascontiguousarray(P[idx])
        t = np.array(seq.t, dtype=np.float64)  # a writable copy: the kernels are compiled for those
        self.reset(seq.fps)
        c0 = time.perf_counter()
        q, bal, q_unbal, limited, ms = self._process(P, t, imu_rp)
        elapsed = time.perf_counter() - c0
        motion = Motion(
            t=t - t[0],
            q=q,
            joint_names=self.robot.joint_names,
            fps=seq.fps,
            robot=self.robot.name,
            mode=self._mode,
            stability=bal.stability,
            com=bal.com,
            source=str(seq.source.get("path", "")),
            meta={"format": str(seq.source.get("format", "")), "balance": self.settings.balance.enabled},
        )
        return PipelineResult(
            motion=motion,
            balance=bal,
            q_unbalanced=q_unbal,
            limit_hits=int(limited.sum()),
            outliers_rejected=self._gate.rejected,
            ms_per_frame=elapsed * 1e3 / len(seq),
            tracked=tracked,
            positions_used=P,
            stage_ms=ms,
        )

    def step(self, skeleton: Skeleton, imu_rp: tuple[float, float] | None = None) -> JointCommand:
        """One fresh skeleton → one command (state carried to the next call)."""
        if self.settings.filters.preset == "zero_phase":
            raise ConfigError("filter preset 'zero_phase' smooths whole recordings: live, use paper or one_euro")
        P = np.array(skeleton.positions, dtype=np.float64).reshape(1, 20, 3)  # writable, as compiled for
        t = np.array([skeleton.t], dtype=np.float64)
        imu = None if imu_rp is None else np.asarray(imu_rp, dtype=np.float64).reshape(1, 2)
        q, bal, _, limited, _ = self._process(P, t, imu, reuse=True)
        cmd = JointCommand(
            t=skeleton.t,
            q=q[0],
            stability=int(bal.stability[0]),
            com=bal.com[0],
            limited=limited[0],
            held=False,
            support=("double", "left", "right")[int(bal.support[0])],
        )
        self.limit_hits += int(limited.sum())
        self._last = cmd
        return cmd

    def hold(self, t: float) -> JointCommand:
        """The last command again (or the standing pose before any), for a tick with no fresh skeleton."""
        if self._last is None:
            q = self.robot.standing_q + self.calibration
            return JointCommand(t=t, q=q, held=True)
        last = self._last
        return JointCommand(
            t=t,
            q=last.q,
            stability=last.stability,
            com=last.com,
            limited=last.limited,
            held=True,
            support=last.support,
        )

    def warm_up(self) -> None:
        """One step on a synthetic standing person, then a reset: the first step loads the compiled streaming
        path, which must not happen inside the 50 Hz loop."""
        from kinemimic.skeleton import N_JOINTS, TRACKED
        from kinemimic.sources.choreography import Body, skeleton_from_angles

        p = skeleton_from_angles({}, Body.from_height(1.75), 1)[0]
        self.step(Skeleton(0.0, p, np.full(N_JOINTS, TRACKED, np.int8), 1))
        self.reset()

    @property
    def outliers_rejected(self) -> int:
        return self._gate.rejected


def describe_settings(settings: PipelineSettings) -> dict[str, Any]:
    """The settings as a plain dict, for reports."""
    from dataclasses import asdict

    return asdict(settings)


def settings_from_options(
    *,
    mode: str = "show",
    no_balance: bool = False,
    window: int = 6,
    leg_window: int = 18,
    trunk_window: int = 30,
    calibration: str | None = None,
    filter: str = "paper",
) -> PipelineSettings:
    """The pipeline's settings from the command line's options: the mode, the balance stage off, the moving
    averages' windows (samples of a 30 Hz sensor), a calibration file (TOML) and the smoother preset
    (``FilterSettings.preset``); a bad value is a one-line ConfigError naming the option."""
    if filter not in FILTER_CHOICES:
        raise ConfigError(f"--filter {filter!r}: choose one of {', '.join(FILTER_CHOICES)}")
    for opt, val in (("--window", window), ("--leg-window", leg_window), ("--trunk-window", trunk_window)):
        if val < 1:
            raise ConfigError(f"{opt} {val}: must be at least 1")
    s = PipelineSettings()
    s = replace(
        s,
        filters=replace(s.filters, window=window, leg_window=leg_window, trunk_window=trunk_window, preset=filter),
        balance=BalanceSettings(enabled=not no_balance),
    )
    if calibration:
        from kinemimic.calibration import Calibration

        s = replace(s, calibration_rad=dict(Calibration.load(calibration).offsets_rad))
    return s.with_mode(mode)
