"""Per-robot calibration: constant joint offsets added to the reference angles (paper §6.1).

Each physical robot's servo horns sit a few degrees off; a calibration offset ``c`` per joint makes the
robot's initial pose match the model: the servo is commanded ``sign * (q + c) + offset``
(see :mod:`kinemimic.servo.servomap`).

File format (TOML, UTF-8)::

    format_version = 1
    robot = "mbot"            # optional

    [offsets_deg]             # joint name = offset in degrees; joints not listed have offset 0
    l_shoulder_pitch = 3.5
    r_knee = -1.25
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType

import numpy as np
from numpy.typing import NDArray

from kinemimic.atomic import atomic_path
from kinemimic.errors import ConfigError, InputFormatError

FORMAT_VERSION = 1
_TOP_KEYS = frozenset({"format_version", "robot", "offsets_deg"})
_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")


@dataclass(frozen=True)
class Calibration:
    """Constant joint offsets of one robot: ``offsets_rad`` maps joint name → offset (rad, finite).

    ``robot`` optionally names the robot profile the offsets belong to.
    """

    offsets_rad: Mapping[str, float] = field(default_factory=dict)
    robot: str | None = None

    def __post_init__(self) -> None:
        offsets: dict[str, float] = {}
        for name, value in dict(self.offsets_rad).items():
            if not isinstance(name, str) or not name:
                raise ConfigError(f"calibration: joint names must be non-empty strings, got {name!r}")
            v = float(value)
            if not math.isfinite(v):
                raise ConfigError(f"calibration: offset of {name!r} must be finite, got {value!r}")
            offsets[name] = v
        object.__setattr__(self, "offsets_rad", MappingProxyType(offsets))

    @classmethod
    def from_degrees(cls, offsets_deg: Mapping[str, float], robot: str | None = None) -> Calibration:
        """Build from offsets in degrees."""
        return cls({k: math.radians(float(v)) for k, v in offsets_deg.items()}, robot)

    def as_array(self, joint_names: Sequence[str] | Iterable[str]) -> NDArray[np.float64]:
        """Offsets (rad), ``(n,)`` in the order of ``joint_names``; 0 for joints without an offset.

        Raises :class:`ConfigError` when the calibration names a joint that is not in ``joint_names``.
        """
        names = [str(n) for n in joint_names]
        unknown = sorted(set(self.offsets_rad) - set(names))
        if unknown:
            raise ConfigError(f"calibration has offsets for unknown joint(s) {unknown}")
        return np.array([self.offsets_rad.get(n, 0.0) for n in names], dtype=np.float64)

    # ------------------------------------------------------------------ files

    @classmethod
    def load(cls, path: str | Path, joint_names: Iterable[str] | None = None) -> Calibration:
        """Read a calibration TOML file; with ``joint_names``, a key naming another joint is an error.

        Raises :class:`InputFormatError` (with the line of the offending key where it can be found).
        """
        path = Path(path)
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise InputFormatError(path, None, f"cannot read calibration: {exc}") from None
        try:
            doc = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            m = re.search(r"line (\d+)", str(exc))
            raise InputFormatError(path, int(m.group(1)) if m else None, f"not valid TOML: {exc}") from None
        version = doc.get("format_version")
        if version != FORMAT_VERSION or isinstance(version, bool):
            raise InputFormatError(
                path,
                _key_line(text, None, "format_version"),
                f"format_version must be {FORMAT_VERSION}, got {version!r}",
            )
        for key in doc:
            if key not in _TOP_KEYS:
                raise InputFormatError(path, _key_line(text, None, key), f"unknown key {key!r}")
        robot = doc.get("robot")
        if robot is not None and not isinstance(robot, str):
            raise InputFormatError(path, _key_line(text, None, "robot"), "robot must be a string")
        table = doc.get("offsets_deg", {})
        if not isinstance(table, dict):
            raise InputFormatError(path, _key_line(text, None, "offsets_deg"), "offsets_deg must be a table")
        known = None if joint_names is None else set(joint_names)
        offsets: dict[str, float] = {}
        for name, value in table.items():
            line = _key_line(text, "offsets_deg", name)
            if known is not None and name not in known:
                raise InputFormatError(path, line, f"offsets_deg.{name}: unknown joint {name!r}")
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise InputFormatError(
                    path,
                    line,
                    f"offsets_deg.{name}: offset must be a finite number of degrees, got {value!r}",
                )
            offsets[name] = math.radians(float(value))
        return cls(offsets, robot)

    def save(self, path: str | Path) -> None:
        """Write the calibration as TOML (offsets in degrees, sorted by joint name), atomically."""
        lines = [
            "# kinemimic servo calibration: constant joint offsets added to the reference angles",
            f"format_version = {FORMAT_VERSION}",
        ]
        if self.robot is not None:
            lines.append(f"robot = {_toml_string(self.robot)}")
        lines += ["", "[offsets_deg]"]
        for name in sorted(self.offsets_rad):
            lines.append(f"{_toml_key(name)} = {math.degrees(self.offsets_rad[name])!r}")
        with atomic_path(path) as tmp:
            tmp.write_text("\n".join(lines) + "\n", encoding="utf-8")


def _toml_string(s: str) -> str:
    out = []
    for ch in s:
        if ch in '"\\':
            out.append("\\" + ch)
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04X}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _toml_key(s: str) -> str:
    return s if _BARE_KEY.fullmatch(s) else _toml_string(s)


def _key_line(text: str, table: str | None, key: str) -> int | None:
    """1-based line where ``key`` is assigned (inside ``[table]``, or at top level), or None if not found."""
    current: str | None = None
    want = {key, _toml_string(key), f"'{key}'"}
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        header = re.fullmatch(r"\[\s*([^\[\]]+?)\s*\]\s*(#.*)?", line)
        if header:
            current = header.group(1).strip().strip('"').strip("'")
            if table is None and current == key:
                return number
            continue
        if current != table or "=" not in line:
            continue
        lhs = line.split("=", 1)[0].strip()
        if lhs in want or lhs.strip('"').strip("'") == key:
            return number
    return None
