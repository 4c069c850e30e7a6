"""Operator selection (paper §6.2): of the people in view, the one who raises a hand takes control.

A hand is raised when HandLeft or HandRight (the wrist when the hand is not tracked) is above the Head by
``margin_m`` in the camera frame (y up), all three tracked or inferred. Whoever keeps a hand raised for
``raise_hold_s`` (0.5 s) becomes the operator and keeps control, hands up or down, until

- a ``switch_operator`` command (:meth:`OperatorSelector.switch`): control is released, and the next person
  who raises a hand for ``raise_hold_s`` after the switch takes over (the previous operator may too), or
- the operator is out of view (absent from the frames, or not tracked) for ``lost_timeout_s`` (2 s): control
  is released, and anyone who has been raising a hand for ``raise_hold_s`` by then takes over at once.

Everyone else is ignored. With ``policy="first"`` no gesture is needed: the first tracked body takes control
(for single-person recordings); the release rules are the same. ``policy="auto"`` fits the scene: a person
who is the only tracked body in view for ``settle_s`` (1 s) takes control without a gesture; with several in
view, the raised hand picks one (a raised hand also picks a person alone, after ``raise_hold_s``). Frames in
which nobody is seen, up to ``ALONE_GAP_S`` (0.5 s) in a row, do not restart the settling time (a camera's
detector misses frames). After a switch with one person in view, the settling time starts again.

:attr:`OperatorSelector.history` keeps every change of operator (``(t, body id or None)``), for
:func:`operator_time`: the seconds of a take with an operator and the number of times control passed to a person.

Pure logic with explicit times: :meth:`OperatorSelector.update` takes the bodies of one frame and the frame's
time (s); no threads, no clock.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from kinemimic.skeleton import NOT_TRACKED, Joint, Skeleton

__all__ = ["OperatorEvent", "OperatorSelector", "OperatorSettings", "OperatorTime", "hand_raised", "operator_time"]

POLICIES = ("raise_hand", "first", "auto")
#: Frames without anyone shorter than this (s) do not restart the settling time (a detector misses frames).
ALONE_GAP_S = 0.5


@dataclass(frozen=True)
class OperatorSettings:
    """``raise_hold_s`` s a hand must stay up; ``margin_m`` m above the head; ``lost_timeout_s`` s out of view
    before control is released; ``policy`` ``"raise_hand"`` (the paper), ``"first"`` or ``"auto"``;
    ``settle_s`` s a person must be alone in view to take control under ``"auto"``."""

    raise_hold_s: float = 0.5
    margin_m: float = 0.05
    lost_timeout_s: float = 2.0
    policy: str = "raise_hand"
    settle_s: float = 1.0

    def __post_init__(self) -> None:
        if self.policy not in POLICIES:
            raise ValueError(f"OperatorSettings.policy must be one of {POLICIES}, got {self.policy!r}")
        if self.raise_hold_s < 0 or self.lost_timeout_s < 0 or self.settle_s < 0:
            raise ValueError("OperatorSettings: raise_hold_s, lost_timeout_s and settle_s must be >= 0 s")


@dataclass(frozen=True)
class OperatorEvent:
    """``kind`` is ``"acquired"`` or ``"released"``; ``reason`` says why (``raised_hand``, ``first``,
    ``alone`` (the only person in view for ``settle_s``), ``switch``, ``lost``)."""

    t: float
    kind: str
    body_id: int
    reason: str


def _visible(s: Skeleton, j: Joint) -> bool:
    return bool(s.state[int(j)] > NOT_TRACKED)


def _hand_y(s: Skeleton, hand: Joint, wrist: Joint) -> float | None:
    if _visible(s, hand):
        return float(s.positions[int(hand), 1])
    if _visible(s, wrist):
        return float(s.positions[int(wrist), 1])
    return None


def hand_raised(s: Skeleton, margin_m: float = 0.05) -> bool:
    """True when either hand (or its wrist) is more than ``margin_m`` m above the head (camera y up)."""
    if not _visible(s, Joint.HEAD):
        return False
    head_y = float(s.positions[int(Joint.HEAD), 1])
    for hand, wrist in ((Joint.HAND_LEFT, Joint.WRIST_LEFT), (Joint.HAND_RIGHT, Joint.WRIST_RIGHT)):
        y = _hand_y(s, hand, wrist)
        if y is not None and y > head_y + margin_m:
            return True
    return False


@dataclass(frozen=True)
class OperatorTime:
    """Of a take: ``seconds`` with an operator, ``changes`` (times control passed to a person during it, the
    first operator included), ``ids`` (the operators, in order)."""

    seconds: float
    changes: int
    ids: tuple[int, ...]


def operator_time(history: Sequence[tuple[float, int | None]], t_start: float, t_end: float) -> OperatorTime:
    """:class:`OperatorTime` of the interval [``t_start``, ``t_end``] s from ``history``: ``(t, operator id or
    None)`` changes in time order (:attr:`OperatorSelector.history`); before the first entry, no operator."""
    current: int | None = None
    for t, bid in history:
        if t > t_start:
            break
        current = bid
    seconds = 0.0
    changes = 0
    ids: list[int] = [] if current is None else [current]
    since = t_start
    for t, bid in history:
        if t <= t_start:
            continue
        if t > t_end:
            break
        if current is not None:
            seconds += t - since
        if bid is not None and bid != current:
            changes += 1
            ids.append(bid)
        current, since = bid, t
    if current is not None:
        seconds += max(t_end - since, 0.0)
    return OperatorTime(seconds, changes, tuple(ids))


class OperatorSelector:
    """Who controls the robot: :meth:`update` per frame returns the operator's skeleton, or None.

    ``on_event``, when set, is called with each :class:`OperatorEvent` as it happens (on the caller's thread).
    """

    def __init__(self, settings: OperatorSettings | None = None) -> None:
        self.settings = settings or OperatorSettings()
        self.operator_id: int | None = None
        self._last_seen: float | None = None  # when the operator was last in view (s)
        self._raised_since: dict[int, float] = {}
        self._order: dict[int, int] = {}
        self._n_raises = 0
        self._alone: tuple[int, float] | None = None  # (the only body in view, since when)
        self._alone_seen = 0.0
        self.events: deque[OperatorEvent] = deque(maxlen=256)
        #: Every change of operator: ``(t, body id)`` when one takes control, ``(t, None)`` when released.
        self.history: list[tuple[float, int | None]] = []
        self.on_event: Callable[[OperatorEvent], None] | None = None

    def _emit(self, event: OperatorEvent) -> None:
        self.events.append(event)
        self.history.append((event.t, event.body_id if event.kind == "acquired" else None))
        if self.on_event is not None:
            self.on_event(event)

    def switch(self, t: float) -> None:
        """Release the operator at ``t`` s (the ``switch_operator`` command); whoever then raises a hand for
        ``raise_hold_s`` takes over (a hand already up counts from the first frame after the switch); under
        ``"auto"`` a person alone in view takes over again after ``settle_s``."""
        if self.operator_id is not None:
            self._emit(OperatorEvent(float(t), "released", self.operator_id, "switch"))
        self.operator_id = None
        self._last_seen = None
        self._raised_since.clear()
        self._alone = None

    def reset(self) -> None:
        """Forget everything (a new run)."""
        self.operator_id = None
        self._last_seen = None
        self._raised_since.clear()
        self._alone = None
        self.events.clear()
        self.history.clear()

    def update(self, bodies: Sequence[Skeleton], t: float) -> Skeleton | None:
        """The operator's skeleton in this frame of ``bodies`` at ``t`` s, or None (no operator, or not in
        view).

        Bodies that are not :attr:`Skeleton.tracked` count as out of view.
        """
        st = self.settings
        present = {b.body_id: b for b in bodies if b.tracked}
        # Hand timers of everyone in view (the operator's too: a released operator may take over again).
        for bid in list(self._raised_since):
            if bid not in present:
                del self._raised_since[bid]
        for bid, b in present.items():
            if hand_raised(b, st.margin_m):
                if bid not in self._raised_since:
                    self._raised_since[bid] = t
                    self._n_raises += 1
                    self._order[bid] = self._n_raises
            else:
                self._raised_since.pop(bid, None)
        if len(present) == 1:
            (only,) = present
            if self._alone is None or self._alone[0] != only:
                self._alone = (only, t)
            self._alone_seen = t
        elif present or (self._alone is not None and t - self._alone_seen > ALONE_GAP_S):
            self._alone = None  # several in view, or the one person gone for longer than a detection gap

        if self.operator_id is not None:
            op = present.get(self.operator_id)
            if op is not None:
                self._last_seen = t
                return op
            if self._last_seen is not None and t - self._last_seen < st.lost_timeout_s:
                return None
            self._emit(OperatorEvent(t, "released", self.operator_id, "lost"))
            self.operator_id = None
            self._last_seen = None

        found = self._candidate(present, t)
        if found is None:
            return None
        candidate, reason = found
        self.operator_id = candidate
        self._last_seen = t
        self._emit(OperatorEvent(t, "acquired", candidate, reason))
        return present[candidate]

    def _candidate(self, present: dict[int, Skeleton], t: float) -> tuple[int, str] | None:
        if not present:
            return None
        if self.settings.policy == "first":
            return min(present), "first"
        ready = [
            bid
            for bid, since in self._raised_since.items()
            if bid in present and t - since >= self.settings.raise_hold_s - 1e-9
        ]
        if ready:
            # The one who raised first; the order of raising breaks ties between equal start times.
            return min(ready, key=lambda bid: (self._raised_since[bid], self._order.get(bid, 0))), "raised_hand"
        if self.settings.policy == "auto" and self._alone is not None:
            only, since = self._alone
            if t - since >= self.settings.settle_s - 1e-9:
                return only, "alone"
        return None
