"""The ``KIND:TARGET?key=value&…`` specs of live sources and sinks: their options parsed and checked, each
error one line naming the spec (``what`` is "source" or "sink")."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any
from urllib.parse import parse_qsl

from kinemimic.errors import ConfigError


def options(what: str, spec: str, kind: str, query: str, known: Sequence[str]) -> dict[str, str]:
    """The ``key=value`` pairs of ``query``; ConfigError for a malformed query or a key not in ``known``."""
    try:
        pairs = parse_qsl(query, keep_blank_values=True, strict_parsing=bool(query))
    except ValueError:
        raise ConfigError(f"{what} {spec!r}: options must be written ?key=value&key=value") from None
    out = dict(pairs)
    unknown = sorted(set(out) - set(known))
    if unknown:
        raise ConfigError(
            f"{what} {spec!r}: unknown option {unknown[0]!r} for {kind} (known: {', '.join(known) or 'none'})"
        )
    return out


def flag(what: str, spec: str, key: str, value: str) -> bool:
    """An option that is on (1, true, yes, on) or off (0, false, no, off)."""
    v = value.strip().lower()
    if v in ("1", "true", "yes", "on"):
        return True
    if v in ("0", "false", "no", "off"):
        return False
    raise ConfigError(f"{what} {spec!r}: option {key}={value!r} must be 0 or 1")


def number(
    what: str, spec: str, key: str, value: str, kind: type = float, minimum: float | None = None, positive: bool = False
) -> Any:
    """An ``int`` or ``float`` option, at least ``minimum`` or (``positive``) finite and above 0."""
    try:
        x = kind(value)
    except ValueError:
        name = "an integer" if kind is int else f"a {kind.__name__}"
        raise ConfigError(f"{what} {spec!r}: option {key}={value!r} is not {name}") from None
    if positive and not (x > 0 and math.isfinite(x)):
        raise ConfigError(f"{what} {spec!r}: option {key}={value!r} must be positive")
    if minimum is not None and x < minimum:
        raise ConfigError(f"{what} {spec!r}: option {key}={value!r} must be >= {minimum}")
    return x
