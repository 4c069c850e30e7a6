"""What ``run`` and ``record`` say about the operator: a terminal line when the session starts waiting for an
operator and when one is chosen or lost, the take's time with an operator, and the check that a take had one.
"""

from __future__ import annotations

import sys
from typing import Any

__all__ = ["EMPTY_TAKE_EXIT", "announce_operator", "operator_summary", "check_operator"]

#: Exit code of a take in which nobody was the operator (without ``--allow-empty``).
EMPTY_TAKE_EXIT = 1


def _rule(settings: Any) -> str:
    if settings.policy == "first":
        return "the first person in view leads"
    hand = f"raise a hand above your head for {settings.raise_hold_s:g} s"
    if settings.policy == "auto":
        return f"one person in view leads after {settings.settle_s:g} s; with several, {hand}"
    return hand


_WHY = {"alone": "alone in view", "raised_hand": "raised a hand", "first": "first in view"}


def announce_operator(rt: Any, out: Any = None) -> None:
    """Print on ``out`` (stderr) that the session waits for an operator, and each change as it happens (from
    the loop's thread: ``rt.operator.on_event``)."""
    stream = out if out is not None else sys.stderr
    settings = rt.operator.settings

    def say(text: str) -> None:
        print(text, file=stream, flush=True)

    def on_event(e: Any) -> None:
        if e.kind == "acquired":
            say(f"operator: person {e.body_id} leads ({_WHY.get(e.reason, e.reason)}); the robot follows")
        elif e.reason == "lost":
            say(
                f"operator: person {e.body_id} out of view for {settings.lost_timeout_s:g} s; the robot holds its "
                f"safe pose, waiting for an operator ({_rule(settings)})"
            )
        else:
            say(f"operator: released; the robot holds its safe pose, waiting for an operator ({_rule(settings)})")

    rt.operator.on_event = on_event
    say(f"operator: waiting; the robot holds its safe pose until someone leads ({_rule(settings)})")


def operator_summary(rt: Any, t_start: float, t_end: float) -> dict[str, Any]:
    """``{"operator_s", "operator_changes", "operator_ids"}`` of the take [``t_start``, ``t_end``] s."""
    from kinemimic.runtime import operator_time

    took = operator_time(rt.operator.history, t_start, t_end)
    return {"operator_s": round(took.seconds, 3), "operator_changes": took.changes, "operator_ids": list(took.ids)}


def check_operator(summary: dict[str, Any], allow_empty: bool, what: str = "take") -> int:
    """0, or (with a warning on stderr) :data:`EMPTY_TAKE_EXIT` when nobody was the operator in the take and
    ``allow_empty`` is off."""
    if summary["operator_s"] > 0 or summary["operator_changes"] > 0:
        return 0
    note = "" if allow_empty else " (--allow-empty accepts such a take)"
    print(
        f"kinemimic: warning: nobody was the operator during the {what}; the robot stood still{note}", file=sys.stderr
    )
    return 0 if allow_empty else EMPTY_TAKE_EXIT
