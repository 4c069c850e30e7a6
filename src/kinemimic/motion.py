"""``JointCommand`` (one tick) and ``Motion`` (a recorded program) with its ``.npz`` file and edits.

The motion file is a ``.npz`` with ``t`` (T,) float64 s, ``q`` (T, n) float64 rad, ``joint_names`` (n,) str,
``fps``, ``robot``, ``mode``, ``stability`` (T,) int8 (0 stable, 1 at the limit, 2 corrected), ``com`` (T, 3) m in
the robot frame, ``source`` str and ``format_version``; optionally the operator's skeleton the motion came
from, ``skeleton`` (T, 20, 3) float64 m in the sensor's camera frame (Kinect SDK joint order,
:mod:`kinemimic.skeleton`) with ``skeleton_state`` (T, 20) int8 (0 not tracked, 1 inferred, 2 tracked); files
without them load as before. No pickle: every array is a plain dtype.
"""

from __future__ import annotations

import csv
import io
import json
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from kinemimic.atomic import atomic_path
from kinemimic.errors import InputFormatError

FloatArray = NDArray[np.float64]

FORMAT_VERSION = 1

STABLE = 0
LIMIT = 1
CORRECTED = 2
STABILITY_NAMES = ("stable", "limit", "corrected")

MODES = ("show", "mirror")


def _ro(a: Any, dtype: Any = np.float64) -> NDArray[Any]:
    a = np.array(a, dtype=dtype, copy=True)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class JointCommand:
    """What the pipeline emits for one tick: ``q`` (n,) rad in the profile's order at time ``t`` s.

    ``stability`` is 0 stable / 1 at the limit / 2 corrected; ``com`` (3,) m in the robot frame;
    ``limited`` (n,) bool where a joint limit clamped; ``held`` when no fresh skeleton drove this tick.
    """

    t: float
    q: FloatArray
    stability: int = STABLE
    com: FloatArray = field(default_factory=lambda: np.zeros(3))
    limited: NDArray[np.bool_] | None = None
    held: bool = False
    support: str = "double"

    def __post_init__(self) -> None:
        q = np.asarray(self.q, dtype=np.float64)
        if q.ndim != 1:
            raise ValueError(f"JointCommand.q must have shape (n,), got {q.shape}")
        object.__setattr__(self, "q", _ro(q))
        object.__setattr__(self, "com", _ro(np.asarray(self.com, dtype=np.float64).reshape(3)))
        if self.limited is not None:
            object.__setattr__(self, "limited", _ro(self.limited, np.bool_))


@dataclass(frozen=True)
class Motion:
    """A motion of one robot: ``t`` (T,) s, ``q`` (T, n) rad, per-frame ``stability`` (T,) and ``com`` (T, 3);
    ``skeleton`` (T, 20, 3) m camera frame and ``skeleton_state`` (T, 20) the source skeleton, or None."""

    t: FloatArray
    q: FloatArray
    joint_names: tuple[str, ...]
    fps: float
    robot: str
    mode: str = "show"
    stability: NDArray[np.int8] | None = None
    com: FloatArray | None = None
    source: str = ""
    meta: dict[str, Any] = field(default_factory=dict)
    skeleton: FloatArray | None = None
    skeleton_state: NDArray[np.int8] | None = None

    def __post_init__(self) -> None:
        t = np.asarray(self.t, dtype=np.float64)
        q = np.asarray(self.q, dtype=np.float64)
        T = t.shape[0] if t.ndim == 1 else -1
        if t.ndim != 1 or q.shape != (T, len(self.joint_names)):
            raise ValueError(f"Motion: t must be (T,) and q (T, {len(self.joint_names)}); got {t.shape}, {q.shape}")
        if self.mode not in MODES:
            raise ValueError(f"Motion.mode must be one of {MODES}, got {self.mode!r}")
        st = np.zeros(T, np.int8) if self.stability is None else np.asarray(self.stability, np.int8)
        com = np.zeros((T, 3)) if self.com is None else np.asarray(self.com, np.float64)
        if st.shape != (T,) or com.shape != (T, 3):
            raise ValueError(f"Motion: stability must be ({T},) and com ({T}, 3); got {st.shape}, {com.shape}")
        object.__setattr__(self, "t", _ro(t))
        object.__setattr__(self, "q", _ro(q))
        object.__setattr__(self, "joint_names", tuple(str(n) for n in self.joint_names))
        object.__setattr__(self, "stability", _ro(st, np.int8))
        object.__setattr__(self, "com", _ro(com))
        object.__setattr__(self, "fps", float(self.fps))
        if self.skeleton is not None:
            sk = np.asarray(self.skeleton, np.float64)
            ss = np.full(sk.shape[:2], 2, np.int8) if self.skeleton_state is None else self.skeleton_state
            ss = np.asarray(ss, np.int8)
            if sk.shape != (T, 20, 3) or ss.shape != (T, 20):
                raise ValueError(
                    f"Motion: skeleton must be ({T}, 20, 3) and skeleton_state ({T}, 20); got {sk.shape}, {ss.shape}"
                )
            object.__setattr__(self, "skeleton", _ro(sk))
            object.__setattr__(self, "skeleton_state", _ro(ss, np.int8))
        elif self.skeleton_state is not None:
            raise ValueError("Motion: skeleton_state given without skeleton")

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def duration_s(self) -> float:
        return float(self.t[-1] - self.t[0]) if len(self) else 0.0

    def sample(self, t: float) -> FloatArray:
        """Joint angles (n,) at time ``t`` s, linearly interpolated (held at the ends)."""
        i = int(np.searchsorted(self.t, t))
        if i <= 0:
            return self.q[0].copy()
        if i >= len(self):
            return self.q[-1].copy()
        t0, t1 = self.t[i - 1], self.t[i]
        w = (t - t0) / (t1 - t0)
        return (1 - w) * self.q[i - 1] + w * self.q[i]

    # ------------------------------------------------------------------------------------------------- edits

    def _with(self, **kw: Any) -> Motion:
        fields = dict(
            t=self.t,
            q=self.q,
            joint_names=self.joint_names,
            fps=self.fps,
            robot=self.robot,
            mode=self.mode,
            stability=self.stability,
            com=self.com,
            source=self.source,
            meta=self.meta,
            skeleton=self.skeleton,
            skeleton_state=self.skeleton_state,
        )
        fields.update(kw)
        return Motion(**fields)

    def trim(self, start_s: float = 0.0, end_s: float | None = None) -> Motion:
        """The part between ``start_s`` and ``end_s`` (s from the first frame), re-timed to start at 0."""
        rel = self.t - self.t[0]
        m = (rel >= start_s) & (rel <= (np.inf if end_s is None else end_s))
        t = self.t[m]
        sk = {} if self.skeleton is None else {"skeleton": self.skeleton[m], "skeleton_state": self.skeleton_state[m]}
        return self._with(
            t=t - t[0] if len(t) else t, q=self.q[m], stability=self.stability[m], com=self.com[m], **sk
        )

    def speed(self, factor: float) -> Motion:
        """Played ``factor`` times faster (2 = twice as fast)."""
        if factor <= 0:
            raise ValueError("speed factor must be positive")
        return self._with(t=(self.t - self.t[0]) / factor, fps=self.fps * factor)

    def concatenate(self, other: Motion) -> Motion:
        """This motion then ``other`` (same robot and joints), one frame interval apart."""
        if other.joint_names != self.joint_names:
            raise ValueError("cannot concatenate motions of different joints")
        dt = 1.0 / self.fps
        t2 = other.t - other.t[0] + self.t[-1] + dt
        sk: dict[str, Any] = {"skeleton": None, "skeleton_state": None}  # kept only where both carry one
        if self.skeleton is not None and other.skeleton is not None:
            sk = {
                "skeleton": np.concatenate([self.skeleton, other.skeleton]),
                "skeleton_state": np.concatenate([self.skeleton_state, other.skeleton_state]),
            }
        return self._with(
            **sk,
            t=np.concatenate([self.t, t2]),
            q=np.concatenate([self.q, other.q]),
            stability=np.concatenate([self.stability, other.stability]),
            com=np.concatenate([self.com, other.com]),
        )

    def loop(self, times: int) -> Motion:
        out = self
        for _ in range(max(0, times - 1)):
            out = out.concatenate(self)
        return out

    def mirrored(self, mirror_index: NDArray[np.int64], mirror_sign: FloatArray) -> Motion:
        """Left and right swapped (the robot's mirror map), the mode flipped, the COM reflected in y."""
        com = self.com * np.array([1.0, -1.0, 1.0])
        mode = "mirror" if self.mode == "show" else "show"
        return self._with(q=self.q[:, mirror_index] * mirror_sign, com=com, mode=mode)

    # -------------------------------------------------------------------------------------------------- files

    def save(self, path: str | Path) -> Path:
        """Write the ``.npz`` motion file atomically (a temporary name renamed into place)."""
        path = Path(path)
        extra: dict[str, Any] = {}
        if self.skeleton is not None:
            extra = {"skeleton": self.skeleton, "skeleton_state": self.skeleton_state}
        with atomic_path(path, suffix=".npz") as tmp:
            with tmp.open("wb") as fh:
                np.savez_compressed(
                    fh,
                    format_version=np.int64(FORMAT_VERSION),
                    t=self.t,
                    q=self.q,
                    joint_names=np.array(self.joint_names, dtype=str),
                    fps=np.float64(self.fps),
                    robot=np.array(self.robot),
                    mode=np.array(self.mode),
                    stability=self.stability,
                    com=self.com,
                    source=np.array(self.source),
                    meta=np.array(json.dumps(self.meta)),
                    **extra,
                )
        return path

    @staticmethod
    def load(path: str | Path) -> Motion:
        """Read a motion file, checking the version and shapes; faults raise :class:`InputFormatError`."""
        path = Path(path)
        if not path.exists():
            raise InputFormatError(path, None, "no such file")
        if not zipfile.is_zipfile(path):
            raise InputFormatError(path, None, "not a kinemimic motion file (not a .npz archive)")
        try:
            with np.load(path, allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
        except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
            raise InputFormatError(path, None, f"not a kinemimic motion file ({exc})") from None
        for key in ("format_version", "t", "q", "joint_names", "fps", "robot"):
            if key not in data:
                raise InputFormatError(path, None, f"not a kinemimic motion file: missing {key!r}")
        version = int(data["format_version"])
        if version != FORMAT_VERSION:
            raise InputFormatError(path, None, f"motion format_version {version} is not supported (expected 1)")
        q = data["q"]
        t = data["t"]
        names = tuple(str(n) for n in data["joint_names"])
        if t.ndim != 1 or q.ndim != 2 or q.shape != (t.shape[0], len(names)):
            raise InputFormatError(path, None, f"shapes do not agree: t {t.shape}, q {q.shape}, {len(names)} joints")
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(t))):
            raise InputFormatError(path, None, "t or q holds NaN or inf")
        if t.shape[0] > 1 and np.any(np.diff(t) <= 0):
            raise InputFormatError(path, None, "t does not increase")
        meta = json.loads(str(data["meta"])) if "meta" in data else {}
        try:
            return Motion(
                t=t,
                q=q,
                joint_names=names,
                fps=float(data["fps"]),
                robot=str(data["robot"]),
                mode=str(data.get("mode", "show")),
                stability=data.get("stability"),
                com=data.get("com"),
                source=str(data.get("source", "")),
                meta=meta,
                skeleton=data.get("skeleton"),
                skeleton_state=data.get("skeleton_state"),
            )
        except ValueError as exc:
            raise InputFormatError(path, None, str(exc)) from None

    def to_csv(self, path: str | Path, degrees: bool = True) -> Path:
        """One column per joint (degrees unless asked otherwise), with time, stability and COM."""
        path = Path(path)
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        unit = "deg" if degrees else "rad"
        w.writerow(["t_s", *[f"{n}_{unit}" for n in self.joint_names], "stability", "com_x_m", "com_y_m", "com_z_m"])
        q = np.rad2deg(self.q) if degrees else self.q
        for i in range(len(self)):
            w.writerow(
                [
                    f"{self.t[i]:.4f}",
                    *[f"{v:.4f}" for v in q[i]],
                    int(self.stability[i]),
                    *[f"{v:.5f}" for v in self.com[i]],
                ]
            )
        with atomic_path(path) as tmp:
            tmp.write_text(buf.getvalue())
        return path
