"""The balance stage's settings, grouped by concern; lengths in m, times in s, angles in degrees, rates per s.

Each feature beyond the paper is a group that can be switched off by setting it to None (``trust``,
``landing``) or its rate to None (the planted stance); :meth:`BalanceSettings.paper_model` is the paper's own
model. ``docs/balance.md`` says what each setting prevents and which recording showed it.
"""

from __future__ import annotations

from dataclasses import MISSING, dataclass, field, fields, is_dataclass, replace
from typing import Any

from kinemimic.errors import ConfigError

__all__ = [
    "BalanceSettings",
    "ComModel",
    "Landing",
    "LegTrust",
    "SingleSupport",
    "Stance",
    "settings_from_dict",
]


@dataclass(frozen=True)
class ComModel:
    """The paper's geometric model (§5.1–5.3).

    ``ball_radius_m``: the COM taken as a ball of this radius (§5.1); None derives it from the robot's backlash
    and COM height. ``center_com``: in double support keep the COM over the middle of the feet with the leg
    lengths, rather than anywhere over the segment between them (False: the paper's model, with Fig. 7's
    correction). ``center_band_m``: in double support the COM may lie this far either side of the feet's
    middle, along the segment between them, before the leg lengths centre it (0: always centred); the band
    closes while a lift is held for single support and over the handover. ``inset_m``: how far inside the
    segment a corrected pose puts the COM.
    """

    ball_radius_m: float | None = None
    center_com: bool = True
    center_band_m: float = 0.005
    inset_m: float = 0.012


@dataclass(frozen=True)
class SingleSupport:
    """When to stand on one leg, and how the weight moves onto it (§5.4).

    ``on_m`` / ``off_m``: the operator's feet height difference (against a baseline learnt over
    ``baseline_tau_s``) that starts / ends single support, held ``debounce_s`` before it starts.
    ``max_flex_deg``: no start while the support leg's hip or knee is flexed beyond this (a bend, a squat, a
    lunge), and an end beyond twice this; 180 turns the check off. ``max_crouch_deg``: no start while the
    robot's own support knee (its last command) is bent beyond this. ``min_trust`` / ``end_trust``: no start
    below this trust in the operator's legs, an end below the other (:class:`LegTrust`).
    ``handover_s``: the blend of V from the feet's segment to the support foot; ``release_at``: the weight
    (0–1) at which the swing foot is let go to its imitated lift; until then it is held on the floor by
    lengthening its leg or dropping the support leg, at most ``max_support_drop_m`` in all, the drop fading at
    ``drop_fade_m_s`` (half that once the foot is released). ``swing_clearance_m``: a released swing foot
    rises at least this far off the support sole's plane.
    """

    on_m: float = 0.07
    off_m: float = 0.035
    debounce_s: float = 0.5
    baseline_tau_s: float = 3.0
    max_flex_deg: float = 15.0
    max_crouch_deg: float = 40.0
    min_trust: float = 0.9
    end_trust: float = 0.5
    handover_s: float = 1.0
    release_at: float = 0.85
    max_support_drop_m: float = 0.03
    drop_fade_m_s: float = 0.03
    swing_clearance_m: float = 0.02


@dataclass(frozen=True)
class Stance:
    """Planted feet: while both bear weight they cannot move against each other.

    ``max_step_m``: in double support, the most the feet may differ in height along the COM's direction
    before both legs are taken toward standing (None: never). ``rate_m_s`` / ``yaw_rate_deg_s``: how fast the
    feet's placement and relative yaw follow the imitation (None: freely); ``feet_gap_m``: the least gap
    between the soles side by side (with the placement rate on). ``support_yaw_rate_deg_s``: on one foot, the
    fastest the body may turn over it (None: freely).
    """

    max_step_m: float | None = 0.01
    rate_m_s: float | None = 0.01
    yaw_rate_deg_s: float | None = 5.0
    feet_gap_m: float = 0.01
    support_yaw_rate_deg_s: float | None = 20.0


@dataclass(frozen=True)
class LegTrust:
    """Follow the operator's legs only as far as the sensor sees them.

    The trust falls from 1 to 0 as the body turns from facing the sensor across ``face_deg`` (the shoulders'
    and hips' lines against the sensor's x axis) or the knees and ankles near the side of the view across
    ``edge`` (|x| / depth), at ``rate_s[0]`` per s, and returns at ``rate_s[1]``; below 1 the legs follow the
    imitation at trust² × ``follow_hz`` per s, and at 0 they stand still.
    """

    face_deg: tuple[float, float] = (50.0, 70.0)
    edge: tuple[float, float] = (0.45, 0.55)
    rate_s: tuple[float, float] = (4.0, 1.0)
    follow_hz: float = 10.0


@dataclass(frozen=True)
class Landing:
    """A swing foot still high when single support ends comes down first, still on one foot.

    Single support that ends with the swing foot higher than ``lift_m`` (or a swing leg that could not reach
    the floor by straightening by more than ``reach_m``; None: only the height counts) stays on that foot
    while both legs go to the standing pose at ``hz`` (first order) until the foot is below ``lift_m`` or the
    legs are within ``done_deg`` of standing; the legs then catch up with the imitation at ``catch_hz`` (None:
    at once) for at most a second.
    """

    lift_m: float = 0.03
    hz: float = 2.0
    done_deg: float = 3.0
    catch_hz: float | None = 3.0
    reach_m: float | None = 0.025


@dataclass(frozen=True)
class BalanceSettings:
    """The balance stage: ``enabled`` False makes it a pass-through (feet flat in the pelvis frame, the COM
    still reported); ``leg_rate_deg_s`` is the fastest any leg joint may move, all leg joints slowed together.
    """

    enabled: bool = True
    model: ComModel = field(default_factory=ComModel)
    single: SingleSupport = field(default_factory=SingleSupport)
    stance: Stance = field(default_factory=Stance)
    trust: LegTrust | None = field(default_factory=LegTrust)
    landing: Landing | None = field(default_factory=Landing)
    leg_rate_deg_s: float = 120.0

    @classmethod
    def paper_model(cls) -> BalanceSettings:
        """The paper's own model: the COM anywhere over the segment between the feet, Fig. 7 correcting what
        falls outside it."""
        return cls(model=ComModel(center_com=False))


def settings_from_dict(base: Any, values: dict[str, Any], where: str = "balance settings") -> Any:
    """``base`` (a settings dataclass) with ``values`` applied: a nested dict for a group, None to switch an
    optional group off, a list for a pair; an unknown key is a one-line ConfigError naming it."""
    if not isinstance(values, dict):
        raise ConfigError(f"{where}: expected an object of fields, got {values!r}")
    known = {f.name: f for f in fields(base)}
    changes: dict[str, Any] = {}
    for key, value in values.items():
        if key not in known:
            raise ConfigError(f"{where}: unknown field {key!r}; choose one of {', '.join(known)}")
        current = getattr(base, key)
        if isinstance(value, dict):
            group = current if current is not None else _default_of(known[key])
            if not is_dataclass(group):
                raise ConfigError(f"{where}.{key}: is a value, not a group of fields")
            changes[key] = settings_from_dict(group, value, f"{where}.{key}")
        elif isinstance(value, list):
            changes[key] = tuple(value)
        else:
            changes[key] = value
    return replace(base, **changes)


def _default_of(f: Any) -> Any:
    if f.default_factory is not MISSING:
        return f.default_factory()
    return f.default
