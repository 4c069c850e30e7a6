"""The balance kernel's inputs as named records: its settings (:class:`BalanceParams`, NamedTuples the compiled
code reads by name) and its state between frames (:data:`STATE_DTYPE`, one structured record).

Units are the kernel's: m, s, rad, and per-second rates; a feature switched off is a rate or a length of 0
(the kernel's test for "off"), as :func:`balance_params` documents per field.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from kinemimic.balance.settings import BalanceSettings
from kinemimic.retarget.kernel import LegGeometry

__all__ = [
    "STATE_DTYPE",
    "BalanceParams",
    "LandingParams",
    "LegGeometry",
    "ModelParams",
    "Scratch",
    "SingleParams",
    "StanceParams",
    "TrustParams",
    "balance_params",
    "new_state",
]


class ModelParams(NamedTuple):
    """The paper's model: the COM ball's radius (m), whether the COM is centred over the feet, the band (m)
    either side of the feet's middle left alone, the inset (m) of a corrected pose, the soles' half length and
    half width (m)."""

    ball_radius: float
    center_com: bool
    center_band: float
    inset: float
    sole_hl: float
    sole_hw: float


class SingleParams(NamedTuple):
    """Single support: start and end heights (m), debounce and baseline time constant (s), the support leg's
    flexion at which it does not start and ends (rad), the robot's own crouch at which it does not start
    (rad), the leg trust below which it does not start and ends, the handover (s), the release weight, the
    drop's cap (m) and fade (m/s), the swing foot's clearance (m)."""

    on: float
    off: float
    debounce: float
    baseline_tau: float
    max_flex: float
    end_flex: float
    max_crouch: float
    min_trust: float
    end_trust: float
    handover: float
    release_at: float
    max_drop: float
    drop_fade: float
    swing_clearance: float


class StanceParams(NamedTuple):
    """Planted feet: the largest step levelled (m; 0: off), the placement's rate (m/s; 0: off), the relative
    yaw's rate (rad/s; 1e9: free), the least gap between the soles (m), the support hip's yaw rate on one foot
    (rad/s; 0: free)."""

    max_step: float
    rate: float
    yaw_rate: float
    feet_gap: float
    support_yaw_rate: float


class TrustParams(NamedTuple):
    """Leg trust: on (1) or off (0), the body's turn (rad) and the legs' nearness to the view's side (|x| /
    depth) over which it falls, its fall and rise rates (1/s), and how fast legs followed below it (Hz)."""

    on: float
    face_lo: float
    face_hi: float
    edge_lo: float
    edge_hi: float
    fall: float
    rise: float
    follow_hz: float


class LandingParams(NamedTuple):
    """Landing: the swing height (m; 0: off) and unreachable length (m; 0: off) that make single support end
    with a landing, its rate (Hz), when it is done (rad from standing), the catch-up rate after it (Hz; 0:
    at once)."""

    lift: float
    hz: float
    done: float
    catch_hz: float
    reach: float


class BalanceParams(NamedTuple):
    """Everything :func:`kinemimic.balance.kernel.balance_frame` reads but the frame: the legs' geometry, the
    groups above, the legs' rate limit (rad/s), the standing pose (n,) rad, the robot's forward kinematics
    (``RobotModel.fk_params``), the model joint ids of the anchors (hip and ankle pitch, left and right) and,
    per leg (2, 3) m in the rest pose, the vector from the ankle pitch anchor to the ankle's centre (where the
    pitch axis meets the roll axis: the point fixed in the foot; zero when the axes cross at the anchor)."""

    leg: LegGeometry
    model: ModelParams
    single: SingleParams
    stance: StanceParams
    trust: TrustParams
    landing: LandingParams
    leg_rate: float
    standing: NDArray[np.float64]
    fk: tuple[Any, ...]
    anc_ids: NDArray[np.int64]
    ankle_offset: NDArray[np.float64]


class Scratch(NamedTuple):
    """Per-call work arrays of the kernel: the feet ``ank``, hips ``hip`` and hip→heel directions ``dhat``
    (2, 3) m, the legs' lengths now ``D`` and before ``D0`` and in full ``Lk`` (2,) m, and the forward
    kinematics' ``qpos``, ``xpos``, ``xmat``, ``anchor``."""

    ank: NDArray[np.float64]
    hip: NDArray[np.float64]
    dhat: NDArray[np.float64]
    D: NDArray[np.float64]
    D0: NDArray[np.float64]
    Lk: NDArray[np.float64]
    qpos: NDArray[np.float64]
    xpos: NDArray[np.float64]
    xmat: NDArray[np.float64]
    anchor: NDArray[np.float64]


#: The state carried between frames (NaN: not yet known). Support phase 0 double / 1 left / 2 right, the
#: handover weights, the last frame's time (s); the support detection's height baseline (m), wanted phase and
#: how long it has been wanted (s); the support legs' drops (m, left foot held / right foot held) and when they
#: were last updated (s); the last commanded leg joints (rad); the planted stance (the left ankle from the right
#: one across the ground plane, m, and the feet's relative yaw, rad); the trust in the operator's legs and the
#: leg joints last followed from them (rad); landing flags (a high swing foot being brought down, brought down
#: until back on both feet, the legs catching up after it: > 0 means yes), the swing foot's height last frame
#: (m) and what of it its leg could not take back (m); the support leg's shortening for a held swing foot (m).
STATE_DTYPE = np.dtype(
    [
        ("support", "f8"),
        ("w_left", "f8"),
        ("w_right", "f8"),
        ("t", "f8"),
        ("baseline", "f8"),
        ("want", "f8"),
        ("pending", "f8"),
        ("drop", "f8", (2,)),
        ("drop_t", "f8"),
        ("q_prev", "f8", (2, 6)),
        ("stance", "f8", (2,)),
        ("stance_yaw", "f8"),
        ("trust", "f8"),
        ("held", "f8", (2, 6)),
        ("landing", "f8"),
        ("landed", "f8"),
        ("lift", "f8"),
        ("catching", "f8"),
        ("reach", "f8"),
        ("keep", "f8", (2,)),
    ]
)


def new_state() -> NDArray[np.void]:
    """A fresh state: one :data:`STATE_DTYPE` record (in an array of one, so the kernel can write to it)."""
    st = np.zeros(1, STATE_DTYPE)
    for name in STATE_DTYPE.names or ():
        if name not in ("support", "w_left", "w_right", "want", "pending", "drop"):
            st[name] = np.nan
    return st


def balance_params(
    settings: BalanceSettings,
    leg: LegGeometry,
    *,
    ball_radius_m: float,
    sole_half_length_m: float,
    sole_half_width_m: float,
    standing_q: NDArray[np.float64],
    fk: tuple[Any, ...],
    anc_ids: NDArray[np.int64],
    ankle_offset: NDArray[np.float64],
) -> BalanceParams:
    """The kernel's record of ``settings`` for one robot (degrees to rad; a feature that is off to the value
    the kernel reads as off)."""
    s = settings
    m, sg, sn = s.model, s.single, s.stance
    tr, ld = s.trust, s.landing
    rad = np.deg2rad
    max_flex = float(rad(sg.max_flex_deg))
    return BalanceParams(
        leg=leg,
        model=ModelParams(float(ball_radius_m), bool(m.center_com), float(m.center_band_m), float(m.inset_m),
                          float(sole_half_length_m), float(sole_half_width_m)),  # fmt: skip
        single=SingleParams(
            on=float(sg.on_m),
            off=float(sg.off_m),
            debounce=float(sg.debounce_s),
            baseline_tau=float(sg.baseline_tau_s),
            max_flex=max_flex,
            end_flex=2.0 * max_flex,
            max_crouch=float(rad(sg.max_crouch_deg)),
            min_trust=float(sg.min_trust),
            end_trust=float(sg.end_trust),
            handover=float(sg.handover_s),
            release_at=float(sg.release_at),
            max_drop=float(sg.max_support_drop_m),
            drop_fade=float(sg.drop_fade_m_s),
            swing_clearance=float(sg.swing_clearance_m),
        ),
        stance=StanceParams(
            max_step=float(sn.max_step_m or 0.0),
            rate=float(sn.rate_m_s or 0.0),
            yaw_rate=float(rad(sn.yaw_rate_deg_s)) if sn.yaw_rate_deg_s is not None else 1e9,
            feet_gap=float(sn.feet_gap_m),
            support_yaw_rate=float(rad(sn.support_yaw_rate_deg_s)) if sn.support_yaw_rate_deg_s is not None else 0.0,
        ),
        trust=TrustParams(
            on=1.0 if tr is not None else 0.0,
            face_lo=float(rad(tr.face_deg[0])) if tr else 0.0,
            face_hi=float(rad(tr.face_deg[1])) if tr else 1.0,
            edge_lo=float(tr.edge[0]) if tr else 0.0,
            edge_hi=float(tr.edge[1]) if tr else 1.0,
            fall=float(tr.rate_s[0]) if tr else 0.0,
            rise=float(tr.rate_s[1]) if tr else 0.0,
            follow_hz=float(tr.follow_hz) if tr else 0.0,
        ),
        landing=LandingParams(
            lift=float(ld.lift_m) if ld else 0.0,
            hz=float(ld.hz) if ld else 0.0,
            done=float(rad(ld.done_deg)) if ld else 0.0,
            catch_hz=float(ld.catch_hz or 0.0) if ld else 0.0,
            reach=float(ld.reach_m or 0.0) if ld else 0.0,
        ),
        leg_rate=float(rad(s.leg_rate_deg_s)),
        standing=np.asarray(standing_q, np.float64),
        fk=fk,
        anc_ids=np.asarray(anc_ids, np.int64),
        ankle_offset=np.ascontiguousarray(ankle_offset, np.float64).reshape(2, 3),
    )
