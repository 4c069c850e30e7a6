"""Static balance by the ankles alone (paper §5), on the paper's simple geometric model.

For each frame, with every other joint held at the imitated pose:

1. the COM (eq. 2) and the feet centres ``P_L``, ``P_R`` (the ankle joints, over the sole centres) in the robot
   frame, by MuJoCo forward kinematics;
2. the vector V (eq. 3): ``V = P_L P_R × (P_L COM × P_L P_R)``, from the segment between the feet to the COM and
   perpendicular to it — or, on one leg (§5.4), ``V = P_support → COM``; a handover blends the two;
3. the side-fall test (eq. 4–6): α = ∠(P_R COM, V), β = ∠(P_L COM, V), γ = ∠(P_R COM, P_L COM) class the pose
   stable (α + β = γ), at the limit (α or β ≈ 0) or unstable (α + β > γ), with the COM taken as a ball whose
   radius is the backlash's uncertainty (§5.1);
4. an unstable pose is corrected as in Fig. 7: V is put through the nearer foot (just inside the segment) and
   the far leg is shortened by the leg-length mechanism of §4.3 until its foot reaches the ground plane;
5. the IMU's measured inclination (roll, pitch) is added to V (§5.4);
6. both ankles (pitch, roll) are set in closed form so each sole's normal is parallel to V; past the ankle
   pitch's limit (a deep bow) the parallel hip pitch takes the rest, so the sole still lies flat.

Beyond the paper's sketch:

- **COM centring** (``center_com``, default on): in double support the feet are levelled across the direction
  from their midpoint to the COM with the leg-length mechanism (a foot "higher" along it is lowered by
  lengthening its leg, or the other leg shortened), which keeps the COM over the middle of the feet rather than
  anywhere over the segment; in physics on the shared recordings it halves the falls. Off, the feet are
  levelled along the pelvis's up axis and Fig. 7 corrects what falls outside the segment.
- **Single-leg handover** (§5.4 sketched it): the operator's feet heights, against a slowly learnt baseline,
  with a debounce and hysteresis, start single support; V turns to the support foot over ``handover_s`` while
  the swing foot is held on the ground (its leg lengthened, or the support leg dropped, since a rigid robot on
  two flat feet cannot shift its COM sideways with its ankles alone); the swing foot is released to its
  imitated lift once V has nearly reached the support foot, and the support leg's drop fades out slowly.
- **When to stand on one leg** (measured in physics on the shared recordings; ``benchmarks/diagnose_falls.py``):
  most falls with balance on came in or just after single-leg support — false starts in bends and pick-ups
  (Kinect's ankles jump when the operator bends), and short lifts (steps, kicks) that end before the weight
  has moved. So single support starts only with the support leg nearly straight, hip and knee within
  ``single_max_flex_deg`` (a flexed support hip or knee is a bend, a crouch or a lunge), after a lift held
  ``debounce_s`` (0.5 s), and the weight moves over ``handover_s`` (1.0 s); it ends, back onto both feet,
  once the support leg flexes beyond twice that (a robot crouched on one leg topples: UTKinect pick-ups). A
  faster handover fell more, not less (0.4 s: 66 of 270 MSR Action3D recordings against 42 at 0.8 s): the
  smooth shift's peak COM acceleration, 6·d/T², moves the ZMP by h/g·a, about 7 mm at 0.8 s for d ≈ 35 mm,
  h ≈ 0.2 m, but 27 mm at 0.4 s, nearly the sole's half width. The falls left after the trunk's window and
  the swing foot's clearance (below) came at the end of a handover: the real COM, still moving sideways at
  some 100–130 mm/s, ran on past the support foot's centre where the model's stopped, and the foot rolled
  onto its outer edge (UTKinect s07 e01 at 50 Hz, s08 e01 at its own rate). 1.0 s instead of 0.8 s took the
  UTKinect whole sequences' falls (three draws) from 3 to 0 at their own rate and from 2 to 1 at 50 Hz,
  MSRC-12 and MSR Action3D staying at 0, and the built-in choreography's kick, which fell with a 1.0 s
  handover on an earlier tree, stands on every draw.
- **Leg rate limit** (``leg_rate_deg_s``, 120°/s, half the servos' speed): the balanced legs move at most that
  fast, all twelve leg joints scaled by one factor so the soles stay parallel (not exactly level: mid-blend
  the feet were measured up to 14 mm apart in height, and levelling them again fell more). A jump in the
  skeleton (Kinect losing the legs) or in the correction (a handover, a lengthened leg) otherwise throws the
  robot off its feet; limiting each joint on its own fell far more often (the ankles lag the hips).
- **Steps the legs cannot level** (``max_step_m``, 10 mm): in double support a lunge or an uneven deep bend
  puts one foot far above the other; levelling them takes leg-length changes of 50–70 mm that drive a knee to
  its limit, and the robot fell. Where the feet would differ by more than ``max_step_m`` along the COM's
  direction, both legs are taken toward the standing pose by the one factor that brings the difference down to
  it (the step is nearly linear in that factor), the COM and feet recomputed by forward kinematics, then
  balanced as usual. In physics this halved the remaining falls (in the settings sweep, MSR Action3D 14 → 7 of
  270, UTKinect actions 16 → 9 of 199, MSRC-12 3 → 2 of 24) for 0.02–0.26° of fidelity.
- **Planted feet** (``stance_rate_m_s``, 10 mm/s; ``stance_yaw_rate_deg_s``, 5°/s): while both feet bear
  weight they cannot move against each other, yet the imitation moves them — an operator walking or turning
  shuffles the feet tens of millimetres and tens of degrees in half a second, and the yaw of a nearly straight
  Kinect leg is barely observed at all. A rigid robot on two planted feet then pitches over its heels although
  the model's COM stays centred. So in double support (and during a handover, until the swing foot is
  released) the left ankle's place from the right one across the ground plane, and the feet's relative yaw,
  follow the imitation at most that fast; the held-back part is split between the legs, half each, in
  opposite directions (the pelvis moves over the planted feet instead), and both legs are solved again in
  closed form for their new hip→ankle lines, the COM recomputed by forward kinematics. A released swing foot
  goes where the operator's goes, and where it lands is the new stance. In the settings sweep this took the
  UTKinect whole sequences from 18 to 10 falls of 20 and MSR Action3D from 8 to 3 of 270, for 0.1–0.7° of
  fidelity. (Holding the placement after the legs' lengths were set, instead of before, kept the feet closer
  to the rates but fell far more: 16 of 20.)
- **Feet apart** (``feet_gap_m``, 10 mm): with both feet down the soles never come closer side by side than
  their widths and this gap. Hips rolled in put the imitated feet 15 mm apart, the soles overlapping: a
  support narrower than one foot, and the robot fell sideways off it (MSR Action3D a18 s03 e02).
- **Back on both feet, level feet**: while the weight returns from one leg, the support leg's drop fades out
  slowly; it used to outlast what the swing foot needed and lift the support foot off the ground by up to
  14 mm, so the robot stood on the other foot alone with the model's COM between the feet. The other leg is
  now shortened by the excess (UTKinect whole sequences 10 → 8 falls, MSRC-12 2 → 1).
- **Legs the sensor cannot see** (``trust_legs``): Kinect tracks the legs of an operator who faces it. Turned
  toward profile, one leg hides behind the other; near the side of the view the legs leave it (|x| / depth
  past 0.45, where the sensor's half-angle of 28.5° gives 0.54). The reported legs then jump about: UTKinect
  s08, walking across the view turned sideways, moves the eight hip and knee joints by 36° per frame between
  them, and most of the UTKinect falls left came in such spells (walking in, turning away to pick something
  up). A trust in the legs falls (at 4/s) as the body turns past 50° (to 0 at 70°) or the legs near the edge
  (to 0 at 0.55), and comes back at 1/s; as it falls the robot's legs follow the imitation ever more slowly
  and at 0 stand still, and no single support starts below 0.9 trust (one under way ends below 0.5). With
  three backlash draws per recording (``sweep_balance.py --seeds 0,1,2``), MSRC-12 fell in 3 of 72 runs and
  UTKinect whole sequences in 14 of 60 without it, 0 and 6 with it; at 35–55° 0 and 7, at 45–65° 1 and 5,
  so the latest onset, which stills the fewest frames, is the default (the raw trust is below 1 in 2% of
  MSRC-12's frames, whose kicks turn the hips, 15% of UTKinect's and 9% of MSR Action3D's).
- **On one foot, a planted foot too** (``support_yaw_rate_deg_s``, 20°/s): once the swing foot is released,
  the support hip's yaw (the body turning over the one foot) changes at most that fast. An operator who
  lifts a knee while turning (UTKinect s05) yawed the robot's support hip by 40° in half a second, and it
  fell on each of three backlash draws; held, it stands on each.
- **A high swing foot comes down first** (``land_lift_m``, 30 mm): UTKinect s03 e02 stands on one leg with the
  other raised far behind and then bends to pick something up. Single support ended with the robot's swing
  foot some 130 mm up; as the weight went back, the support leg crouched (to 90° of knee) to reach it down,
  still on one foot, and the robot fell on every draw. Now single support that ends with the swing foot
  higher than ``land_lift_m`` (along the support foot → COM line) stays on that foot while both legs go to
  the standing pose at ``land_hz`` (the support leg straight, the pelvis level, the swing foot under its
  hip); once the foot is below ``land_lift_m`` (or the legs within ``land_done_deg`` of standing) the weight
  returns as usual, and the legs catch up with the imitation at ``land_catch_hz`` for at most a second. At
  the recordings' own rates (three draws, MSRC-12 / UTKinect whole sequences) it is even, 0 / 3 falls with
  and without (s03 e02 stands, s05 e02 falls instead, 20 s after a landing, from a stance planted side by
  side where the operator's feet were apart). At the live loop's 50 Hz (the recordings resampled), where
  UTKinect's whole sequences fall far more often than at their own 5–8 frames a second, it takes their falls
  from 20 to 14 of 60 runs, MSRC-12 staying at 0 of 72.
- **A released swing foot clears the floor** (``swing_clearance_m``, 20 mm): released to its imitated lift, a
  swing foot can hang a few millimetres over the floor; UTKinect s05 e02 lifts a knee while turning, the
  robot's swing hip yawed 20° and its ankle pitched 25° in a fifth of a second with the foot that low, it
  scraped the floor and the robot fell on every draw at 50 Hz. Once released, the swing foot now rises to at
  least 20 mm off the support sole's plane. At 50 Hz (three draws, MSRC-12 / UTKinect whole sequences, with
  the trunk's one-second window below, a 0.8 s handover) falls went from 0 / 5 to 0 / 2; 15 mm gave s05 e02
  back on two draws, 25 mm 0 / 3 and 35 mm 1 / 5.
- **The trunk, averaged over a second** (``FilterSettings.trunk_window``, before this stage): the trunk
  carries the arms and the head, the most mass above the hips. UTKinect s02 e01's sensor trunk swings from
  one side to the other in its first seconds; averaged over the arms' 0.2 s the robot's trunk roll turned 58°
  in a quarter second, rocked the robot from one foot to the other and it fell on every draw. At 50 Hz (three
  draws) this took MSRC-12 / UTKinect whole sequences from 2 / 15 falls to 0 / 5 (0.6 s: 0 / 11; the trunk
  held to 90°/s or 45°/s instead: 1 / 10 either way), for about 0.2° of fidelity on MSRC-12 and MSR Action3D
  and 0.6° on UTKinect.
- **The support leg's crouch, bounded** (``bounded_crouch``, ``single_max_crouch_deg`` 40°, ``land_reach_m``
  25 mm): a handover crouches the support knee, since the robot tilts over its ankles toward the support foot
  and the swing foot, held on the floor until release, is reached down by shortening the support leg: about
  50° of knee with both legs straight, 60–70° under a lifted knee or a straight leg swung forward. The falls
  left at 50 Hz came from letting the swing foot go with the robot crouched so on one leg. UTKinect s10 e01
  swings a straight leg forward: its support leg straightened within a fifth of a second of release, and the
  robot fell backward; as the weight came back, the straight swing leg could be brought down only by
  crouching the support leg again. In s02 e02 the legs' levelling in double support had crouched the support
  knee to 42° before single support began, and it was let go at 64–71°. Now the lengthened swing leg's
  excess, which came off the support leg whole, counts against ``max_support_drop_m`` (30 mm, with the
  drop), and after release the support leg straightens at half ``drop_fade_m_s``; single support does not
  start while the robot's own support knee is bent past 40°; and single support that ends with a swing leg
  that could not reach the floor by straightening by more than 25 mm lands first, as a high swing foot does.
  MSRC-12 and UTKinect whole sequences, three draws: at 50 Hz 0 / 1 / 0 falls before, 0 / 0 / 0 now; at their
  own rate 0 / 0 / 0 either way (MSR Action3D: none at either rate). Each part alone moved the
  falls rather than removing them (the landing alone: 3; the fade alone: s10 e01 fell 10 s later; a 30°
  threshold: 5, s05 e01 falling on four of six runs as its single support started later, under a far higher
  lift).

No iterations: every step is a few vector products. The per-frame mathematics is compiled
(:mod:`kinemimic.balance.kernel`); this module holds the settings, the state and the driver.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from kinemimic.balance import kernel as balance_kernel
from kinemimic.retarget.geometry import dot
from kinemimic.retarget.solver import Retargeter
from kinemimic.robot.model import RobotModel

FloatArray = NDArray[np.float64]

DOUBLE, LEFT, RIGHT = 0, 1, 2
SUPPORT_NAMES = ("double", "left", "right")


@dataclass(frozen=True)
class BalanceSettings:
    """``enabled`` False makes the stage a pass-through (feet flat in the pelvis frame, COM still reported).

    ``ball_radius_m``: the COM ball (§5.1); None derives it from the robot's backlash and COM height.
    ``single_on_m`` / ``single_off_m``: the operator's feet height difference that starts / ends single-leg
    support (hysteresis); ``handover_s``: the blend time between double and single support.
    ``inset_m``: how far inside the segment a corrected pose puts the COM.
    ``center_com``: in double support keep the COM over the middle of the feet with the leg lengths (default)
    rather than anywhere over the segment between them (the paper's model, with Fig. 7's correction).
    ``single_max_flex_deg``: single support does not start while the support leg's hip or knee is flexed
    beyond this (a bend, a squat, a lunge to pick something up) and ends beyond twice this; 180 turns the
    checks off. ``leg_rate_deg_s``: the fastest any leg joint may move, all leg joints slowed together.
    ``max_step_m``: in double support, the most the feet may differ in height along the COM's direction before both
    legs are taken toward standing (None: never).
    ``stance_rate_m_s`` / ``stance_yaw_rate_deg_s``: how fast the feet's placement and relative yaw may follow
    the imitation while both bear weight (None: freely); ``feet_gap_m``: the least gap between the soles side
    by side while both bear weight (with the stance rates on).
    ``trust_legs``: follow the operator's legs only as far as the sensor can see them; the trust falls from 1
    to 0 as the body turns from facing the sensor across ``trust_face_deg`` (the shoulders' and hips' lines
    against the sensor's x axis) or the knees and ankles near the side of the view across ``trust_edge``
    (|x| / depth), at ``trust_rate_s[0]`` per second, and returns at ``trust_rate_s[1]``; below 1 the legs
    follow the imitation at trust² × ``trust_follow_hz`` per second, and at 0 they stand still.
    ``support_yaw_rate_deg_s``: on one foot (the swing foot released), the fastest the support hip may yaw
    (None: freely; with the stance rates on, as it is part of the planted stance).
    ``land_lift_m``: single support that ends with the swing foot higher than this stays on one foot while both
    legs go to the standing pose (at ``land_hz``, first order) until the foot is below it or the legs are
    within ``land_done_deg`` of standing; the legs then catch up with the imitation at ``land_catch_hz`` (None:
    at once) for at most a second. None turns the landing off.
    ``swing_clearance_m``: once released, the swing foot rises to at least this far off the support sole's plane
    (along V) even where the imitation holds it lower (0: as imitated).
    ``land_reach_m``: single support that ends with a swing leg which could not reach the floor by straightening
    by more than this (a straight leg swung forward or out) lands first too, as a high swing foot does (None:
    only the height counts).
    ``single_max_crouch_deg``: single support does not start while the robot's own support knee (its last
    command) is bent beyond this (180: no check).
    ``bounded_crouch``: the support leg's crouch for a swing foot held on the floor is capped, the lengthened
    swing leg's excess and the drop together at ``max_support_drop_m`` (each measured along the COM's
    direction when set), and once that foot is released the support leg straightens at half ``drop_fade_m_s``
    (False: the excess comes off the support leg whole, and it straightens as the swing foot rises).
    """

    enabled: bool = True
    ball_radius_m: float | None = None
    single_on_m: float = 0.07
    single_off_m: float = 0.035
    debounce_s: float = 0.5
    baseline_tau_s: float = 3.0
    handover_s: float = 1.0
    release_at: float = 0.85
    max_support_drop_m: float = 0.03
    drop_fade_m_s: float = 0.03
    center_com: bool = True
    inset_m: float = 0.012
    single_max_flex_deg: float = 15.0
    leg_rate_deg_s: float = 120.0
    max_step_m: float | None = 0.01
    stance_rate_m_s: float | None = 0.01
    stance_yaw_rate_deg_s: float | None = 5.0
    feet_gap_m: float = 0.01
    trust_legs: bool = True
    trust_face_deg: tuple[float, float] = (50.0, 70.0)
    trust_edge: tuple[float, float] = (0.45, 0.55)
    trust_rate_s: tuple[float, float] = (4.0, 1.0)
    trust_follow_hz: float = 10.0
    support_yaw_rate_deg_s: float | None = 20.0
    land_lift_m: float | None = 0.03
    land_hz: float = 2.0
    land_done_deg: float = 3.0
    land_catch_hz: float | None = 3.0
    land_reach_m: float | None = 0.025
    swing_clearance_m: float = 0.02
    single_max_crouch_deg: float = 40.0
    bounded_crouch: bool = True


@dataclass(frozen=True)
class BalanceResult:
    """Per frame: balanced ``q`` (T, n), ``stability`` (T,) 0/1/2, ``com`` (T, 3) m robot frame, ``support``
    (T,) 0 double / 1 left / 2 right, ``v`` (T, 3) unit V, ``margin_m`` (T,) the model's COM-to-edge margin,
    ``shortened_m`` (T,) how much a leg was shortened, and the paper's angles ``alpha``, ``beta``, ``gamma``."""

    q: FloatArray
    stability: NDArray[np.int8]
    com: FloatArray
    support: NDArray[np.int8]
    v: FloatArray
    margin_m: FloatArray
    shortened_m: FloatArray
    alpha: FloatArray
    beta: FloatArray
    gamma: FloatArray


def smooth01(x: FloatArray) -> FloatArray:
    """0 below 0, 1 above 1, a smooth step between."""
    t = np.clip(x, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _angle(a: FloatArray, b: FloatArray) -> FloatArray:
    """Eq. (4): the angle between vectors (..., 3)."""
    c = dot(a, b) / np.maximum(np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1), 1e-12)
    return np.arccos(np.clip(c, -1.0, 1.0))


@dataclass
class BalanceState:
    """Carried between frames (see :mod:`kinemimic.balance.kernel` for the layout): the support phase, the
    handover weights, the support-detection baseline and debounce, the support legs' drops."""

    vec: NDArray[np.float64] = field(
        default_factory=lambda: np.concatenate(
            [[0, 0, 0, np.nan, np.nan, 0, 0, 0, 0, np.nan], np.full(balance_kernel.STATE_SIZE - 10, np.nan)]
        )
    )

    @property
    def support(self) -> int:
        return int(self.vec[0])


class Balancer:
    """The ankle strategy for one robot; ``run`` takes a whole sequence or one frame (with a state)."""

    def __init__(self, robot: RobotModel, retargeter: Retargeter, settings: BalanceSettings | None = None) -> None:
        self.robot = robot
        self.rt = retargeter
        self.settings = settings or BalanceSettings()
        self.legs = retargeter.legs
        # anchors we need: hip pitch and ankle pitch, both sides
        self._anchor_joints = np.array(
            [self.legs["l"].idx[2], self.legs["l"].idx[4], self.legs["r"].idx[2], self.legs["r"].idx[4]]
        )
        #: the same anchors as the model's joint ids, for the compiled forward kinematics
        self.anchor_ids = np.asarray(robot.joint_ids, np.int64)[self._anchor_joints]
        com0 = robot.com(robot.standing_q)
        sole = robot.rest.site["l_sole"]
        self.com_height_m = float(com0[2] - sole[2])
        r = self.settings.ball_radius_m
        self.ball_radius_m = float(r if r is not None else self.com_height_m * np.tan(robot.backlash_rad))
        s, rt = self.settings, retargeter
        #: the settings and the legs' rest geometry as the kernel's tuple (order: ``balance_kernel.PARAMS``)
        self.params = (
            rt._k_leg_idx, rt._k_leg_w, rt._k_leg_lo, rt._k_leg_hi, rt._k_leg_t0, rt._k_leg_s0, rt._k_leg_n0,
            rt._k_leg_L, float(s.single_on_m), float(s.single_off_m), float(s.debounce_s), float(s.baseline_tau_s),
            float(s.handover_s), float(s.release_at), float(s.max_support_drop_m), float(s.drop_fade_m_s),
            float(s.inset_m), self.ball_radius_m, bool(s.center_com), float(robot.sole_half_length_m),
            float(robot.sole_half_width_m), float(np.deg2rad(s.single_max_flex_deg)),
            float(np.deg2rad(s.leg_rate_deg_s)), float(s.max_step_m or 0.0),
            np.asarray(robot.standing_q, np.float64), robot.fk_params, self.anchor_ids,
            float(s.stance_rate_m_s or 0.0),
            float(np.deg2rad(s.stance_yaw_rate_deg_s)) if s.stance_yaw_rate_deg_s is not None else 1e9,
            float(s.feet_gap_m),
            (1.0 if s.trust_legs else 0.0, float(np.deg2rad(s.trust_face_deg[0])),
             float(np.deg2rad(s.trust_face_deg[1])), float(s.trust_edge[0]), float(s.trust_edge[1]),
             float(s.trust_rate_s[0]), float(s.trust_rate_s[1]), float(s.trust_follow_hz)),
            float(np.deg2rad(s.support_yaw_rate_deg_s)) if s.support_yaw_rate_deg_s is not None else 0.0,
            (float(s.land_lift_m or 0.0), float(s.land_hz), float(np.deg2rad(s.land_done_deg)),
             float(s.land_catch_hz or 0.0), float(s.land_reach_m or 0.0)),
            float(s.swing_clearance_m), float(np.deg2rad(s.single_max_crouch_deg)), bool(s.bounded_crouch),
        )  # fmt: skip
        assert len(self.params) == len(balance_kernel.PARAMS)

    # ---------------------------------------------------------------------------------------------- support

    def run(
        self,
        q: FloatArray,
        t: FloatArray,
        heights: FloatArray | None = None,
        imu_rp: FloatArray | None = None,
        state: BalanceState | None = None,
    ) -> BalanceResult:
        """Balance joint angles ``q`` (T, n) at times ``t`` (T,); ``heights`` (T, 2) the operator's ankle heights
        (left, right) for single-leg detection; ``imu_rp`` (T, 2) measured inclination roll, pitch (rad)."""
        if not self.settings.enabled:
            return self._pass_through(q)
        q = np.array(q, dtype=np.float64, copy=True)
        T = q.shape[0]
        com, anc = self.robot.com_and_anchors(q, self._anchor_joints)
        st = state if state is not None else BalanceState()
        heights = np.zeros((T, 2)) if heights is None else np.ascontiguousarray(heights, dtype=np.float64)
        has_imu = imu_rp is not None
        imu = np.ascontiguousarray(imu_rp, dtype=np.float64).reshape(T, 2) if has_imu else np.zeros((T, 2))
        out = {k: np.empty(T) for k in ("margin", "short", "alpha", "beta", "gamma")}
        stab = np.empty(T, np.int8)
        sup = np.empty(T, np.int8)
        v = np.empty((T, 3))
        balance_kernel.balance_frames(
            q, np.ascontiguousarray(t, dtype=np.float64), heights, imu, has_imu, com, anc, st.vec, self.params,
            stab, sup, v, out["margin"], out["short"], out["alpha"], out["beta"], out["gamma"],
        )  # fmt: skip
        return BalanceResult(q, stab, com, sup, v, out["margin"], out["short"], out["alpha"], out["beta"],
                             out["gamma"])  # fmt: skip

    def _pass_through(self, q: FloatArray) -> BalanceResult:
        """The stage switched off: feet flat in the pelvis frame, the COM and the model's margin still reported."""
        q = np.array(q, dtype=np.float64, copy=True)
        T = q.shape[0]
        com, anc = self.robot.com_and_anchors(q, self._anchor_joints)
        up = np.broadcast_to(np.array([0.0, 0.0, 1.0]), (T, 3))
        for s in ("l", "r"):
            ax = self.legs[s]
            q[:, ax.idx[4:6]] = self.rt.ankles_for_up(s, q[:, ax.idx[:4]], up)
        z = np.zeros(T)
        margin = self._margin(com, anc[:, 1], anc[:, 3], up, np.zeros(T, np.int8))
        zi = np.zeros(T, np.int8)
        return BalanceResult(q, zi, com, zi, np.asarray(up), margin, z, z, z, z)

    def _margin(
        self, com: FloatArray, a_l: FloatArray, a_r: FloatArray, v: FloatArray, support: NDArray[np.integer]
    ) -> FloatArray:
        """Distance (T,) m from the COM's projection along V to the nearest edge of the model's support area
        (negative outside): the segment between the feet widened by the soles."""
        hl, hw = self.robot.sole_half_length_m, self.robot.sole_half_width_m
        line = a_r - a_l
        Lsq = np.maximum(dot(line, line), 1e-12)
        rel = com - a_l
        rel = rel - v * dot(rel, v)[:, None]  # projected onto the ground plane
        lam = dot(rel, line) / Lsq
        L = np.sqrt(Lsq)
        along = np.minimum(lam * L + hw, (1 - lam) * L + hw)
        perp = np.linalg.norm(rel - lam[:, None] * line, axis=-1)
        double = np.minimum(along, hl - perp)
        rel_l = com - a_l
        rel_l = rel_l - v * dot(rel_l, v)[:, None]
        rel_r = com - a_r
        rel_r = rel_r - v * dot(rel_r, v)[:, None]
        single_l = min(hl, hw) - np.linalg.norm(rel_l, axis=-1)
        single_r = min(hl, hw) - np.linalg.norm(rel_r, axis=-1)
        return np.where(support == LEFT, single_l, np.where(support == RIGHT, single_r, double))
