"""Readers for recorded skeletons: every one returns a :class:`~kinemimic.skeleton.SkeletonSequence`.

All readers convert to the package's conventions: the 20 Kinect SDK v1 joints in SDK order, metres, seconds,
and the Kinect camera frame of :mod:`kinemimic.skeleton` (x toward the sensor's left, y up, z away from the
sensor; right-handed). Formats:

- ``"msrc12"``: MSRC-12 gesture ``.csv`` (+ ``.tagstream`` gesture marks), :mod:`.msrc12`;
- ``"utkinect"``: UTKinect-Action3D ``joints_sNN_eMM.txt`` (+ ``actionLabel.txt``), :mod:`.utkinect`;
- ``"msr_action3d"``: MSR Action3D ``aAA_sSS_eEE_skeleton3D.txt``, :mod:`.msr_action3d`;
- ``"bvh"``: Biovision hierarchy motion capture, :mod:`.bvh`;
- ``"ntu_rgbd"``: NTU RGB+D ``.skeleton`` (Kinect v2, 25 joints, several bodies), :mod:`.ntu_rgbd`;
- ``"nw_ucla"``: Northwestern-UCLA ``all_sqe`` JSON, :mod:`.nw_ucla`.

Each format's joints map onto the 20 Kinect v1 joints by a table of :mod:`.joint_map`.

Broken input always raises :class:`~kinemimic.errors.InputFormatError` with the 1-based line at fault
(``None`` when the file as a whole is at fault: missing, empty, unknown format).

The small text helpers below (:func:`read_lines`, :func:`parse_table`) are shared by the readers: a fast numpy
parse of a whole block, and, only when that fails, a line-by-line scan that names the offending line.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from kinemimic.errors import InputFormatError
from kinemimic.skeleton import SkeletonSequence

__all__ = ["FORMATS", "detect_format", "load", "load_segments", "read_lines", "parse_table"]

#: The formats :func:`load` reads.
FORMATS: tuple[str, ...] = ("msrc12", "utkinect", "msr_action3d", "bvh", "ntu_rgbd", "nw_ucla")

#: Column counts of the whitespace-separated numeric formats, as found on their first data line.
_MSRC12_COLUMNS = 1 + 20 * 4
_UTKINECT_COLUMNS = 1 + 20 * 3
_MSR_ACTION3D_COLUMNS = 4


# ------------------------------------------------------------------------------------------------------------
# Shared text helpers.


def read_lines(path: str | Path) -> list[str]:
    """The lines of a text file, without line endings (``\\n`` or ``\\r\\n``); index ``i`` is line ``i + 1``.

    Raises InputFormatError for a missing file (line None, "no such file"), an empty or blank file (line
    None), NUL bytes or bytes that are not UTF-8 (the line that holds them).
    """
    p = Path(path)
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        raise InputFormatError(p, None, "no such file") from None
    except IsADirectoryError:
        raise InputFormatError(p, None, "is a directory, not a file") from None
    except OSError as e:
        raise InputFormatError(p, None, f"cannot read: {e.strerror or e}") from None
    if not data.strip():
        raise InputFormatError(p, None, "empty file")
    nul = data.find(b"\x00")
    if nul >= 0:
        raise InputFormatError(p, data.count(b"\n", 0, nul) + 1, "binary data (NUL byte), not a text file")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        line = data.count(b"\n", 0, e.start) + 1
        raise InputFormatError(p, line, f"not UTF-8 text (byte 0x{data[e.start]:02x}); binary data?") from None
    lines = text.removeprefix("\ufeff").split("\n")
    for i, line in enumerate(lines):
        if line.endswith("\r"):
            lines[i] = line[:-1]
    if lines and lines[-1] == "":
        lines.pop()
    return lines


def parse_table(
    path: str | Path,
    lines: Sequence[str],
    ncols: int,
    first_line: int = 1,
    sep: str | None = None,
) -> np.ndarray:
    """Parse ``lines`` as a (N, ncols) float64 table of finite numbers.

    ``lines[i]`` is line ``first_line + i`` of ``path`` (for error messages); ``sep`` None splits on
    whitespace. Blank lines are not allowed. Fast path: one numpy conversion of all tokens; on any failure a
    scan finds the first bad line and raises InputFormatError naming it (wrong column count, non-numeric
    token, NaN or inf).
    """
    try:
        rows = [line.split(sep) for line in lines]
        table = np.array(rows, dtype=np.float64)
        ok = table.ndim == 2 and table.shape == (len(lines), ncols)
    except ValueError:
        ok = False
    if ok:
        finite = np.isfinite(table)
        if finite.all():
            return table
        bad = int(np.argmin(finite.all(axis=1)))
        _raise_line(path, lines[bad], first_line + bad, ncols, sep)
    for i, line in enumerate(lines):
        _check_line(path, line, first_line + i, ncols, sep)
    # Every line is fine on its own: the failure was the table's shape (cannot happen with the checks above).
    raise InputFormatError(path, None, f"cannot read as a table of {ncols} numbers per line")


def _check_line(path: str | Path, line: str, lineno: int, ncols: int, sep: str | None) -> None:
    tokens = line.split(sep)
    if not line.strip():
        raise InputFormatError(path, lineno, f"blank line where {ncols} numbers were expected")
    if len(tokens) != ncols:
        raise InputFormatError(path, lineno, f"expected {ncols} values, found {len(tokens)} (truncated line?)")
    for col, tok in enumerate(tokens, start=1):
        try:
            v = float(tok)
        except ValueError:
            raise InputFormatError(path, lineno, f"column {col}: {tok.strip()[:40]!r} is not a number") from None
        if not np.isfinite(v):
            raise InputFormatError(path, lineno, f"column {col}: non-finite value {tok.strip()!r}")


def _raise_line(path: str | Path, line: str, lineno: int, ncols: int, sep: str | None) -> None:
    _check_line(path, line, lineno, ncols, sep)
    raise InputFormatError(path, lineno, "cannot read this line")  # pragma: no cover - _check_line raised


# ------------------------------------------------------------------------------------------------------------
# Format detection and dispatch.


def _head_lines(path: Path, n: int = 3, limit: int = 1 << 20) -> list[tuple[int, str]]:
    """Up to ``n`` non-blank (line number, text) pairs from the start of ``path``, checked for binary data."""
    try:
        with path.open("rb") as f:
            head = f.read(limit)
    except FileNotFoundError:
        raise InputFormatError(path, None, "no such file") from None
    except IsADirectoryError:
        raise InputFormatError(path, None, "is a directory, not a file") from None
    except OSError as e:
        raise InputFormatError(path, None, f"cannot read: {e.strerror or e}") from None
    if not head.strip():
        raise InputFormatError(path, None, "empty file")
    raw_lines = head.split(b"\n")
    if len(head) == limit and len(raw_lines) > 1:
        raw_lines = raw_lines[:-1]  # the last one may be cut in the middle of a character
    out: list[tuple[int, str]] = []
    for i, raw in enumerate(raw_lines, start=1):
        if b"\x00" in raw:
            raise InputFormatError(path, i, "binary data (NUL byte), not a text file")
        try:
            text = raw.decode("utf-8").rstrip("\r")
        except UnicodeDecodeError:
            raise InputFormatError(path, i, "not UTF-8 text; binary data?") from None
        if text.strip():
            out.append((i, text))
            if len(out) >= n:
                break
    return out


def _is_number(tok: str) -> bool:
    try:
        float(tok)
    except ValueError:
        return False
    return True


def detect_format(path: str | Path) -> str:
    """The format of ``path`` (one of :data:`FORMATS`), judged from its first lines, not its name (but a video).

    - ``HIERARCHY`` first: ``"bvh"``;
    - numeric lines of 81 values (timestamp + 20 x (x y z w)): ``"msrc12"``;
    - numeric lines of 61 values (frame id + 20 x (x y z)): ``"utkinect"``;
    - numeric lines of 4 values (x y z confidence): ``"msr_action3d"``;
    - a first line of one integer (the frame count): ``"ntu_rgbd"``;
    - a JSON object with ``"skeletons"`` near its start: ``"nw_ucla"``;
    - a file named as a video (``.mp4``, ``.avi``, ``.webm``, ``.mov``, ``.mkv``): ``"video"``, read through the
      pose model.

    Raises InputFormatError (naming the file) for anything else.
    """
    from kinemimic.sources.video import is_video

    if is_video(path):
        return "video"
    p = Path(path)
    head = _head_lines(p)
    first_no, first = head[0]
    if first.lstrip("\ufeff").strip().upper().startswith("HIERARCHY"):
        return "bvh"
    if first.lstrip("\ufeff").lstrip().startswith("{"):
        with p.open("rb") as f:
            if b'"skeletons"' in f.read(1 << 16):
                return "nw_ucla"
        raise InputFormatError(p, first_no, "unknown format: a JSON object without 'skeletons' (N-UCLA)")
    if first.strip().isdigit():
        return "ntu_rgbd"
    counts = set()
    for lineno, text in head:
        tokens = text.split()
        if not all(_is_number(t) for t in tokens):
            raise InputFormatError(
                p,
                lineno,
                "unknown format: neither BVH (HIERARCHY) nor a table of numbers (MSRC-12, UTKinect, MSR Action3D)",
            )
        counts.add(len(tokens))
    by_count = {
        _MSRC12_COLUMNS: "msrc12",
        _UTKINECT_COLUMNS: "utkinect",
        _MSR_ACTION3D_COLUMNS: "msr_action3d",
    }
    if len(counts) == 1 and (n := next(iter(counts))) in by_count:
        return by_count[n]
    raise InputFormatError(
        p,
        first_no,
        f"unknown format: {sorted(counts)} numbers per line (MSRC-12 has 81, UTKinect 61, MSR Action3D 4)",
    )


#: Readers registered by module name (a new format: its name in FORMATS and a line here).
_READERS_LATE = {"ntu_rgbd": "ntu_rgbd", "nw_ucla": "nw_ucla"}


def load(path: str | Path, format: str | None = None, **options: object) -> SkeletonSequence:
    """Read a recording into a :class:`SkeletonSequence` (camera frame, metres, seconds, Kinect joint order).

    ``format`` is one of :data:`FORMATS`, or None to detect it from the content (:func:`detect_format`);
    a video file (``.mp4``, ``.avi``, ``.webm``, ``.mov``; ``format="video"``) goes through the pose model and
    the operator rule (:func:`kinemimic.sources.video.read_video`);
    ``options`` go to the format's reader (e.g. ``scale=`` for BVH, ``labels=`` for UTKinect).
    """
    if format in (None, "video"):
        from kinemimic.sources.video import is_video, read_video

        if format == "video" or is_video(path):
            return read_video(path, **options)  # type: ignore[arg-type]
    fmt = detect_format(path) if format is None else format
    if fmt == "msrc12":
        from kinemimic.sources import msrc12 as reader
    elif fmt == "utkinect":
        from kinemimic.sources import utkinect as reader
    elif fmt == "msr_action3d":
        from kinemimic.sources import msr_action3d as reader
    elif fmt == "bvh":
        from kinemimic.sources import bvh as reader
    else:
        reader = _READERS_LATE.get(fmt)
        if reader is None:
            raise InputFormatError(path, None, f"unknown format {fmt!r}; known: {', '.join(FORMATS)}")
        reader = __import__(f"kinemimic.sources.{reader}", fromlist=["load"])
    return reader.load(path, **options)  # type: ignore[arg-type]


def load_segments(path: str | Path, format: str | None = None, **options: object) -> list[tuple[str, SkeletonSequence]]:
    """The labelled parts of a recording: ``[(label, sequence), ...]`` in the order the labels give.

    Uses ``source["segments"]`` ((label, t_start_s, t_end_s), UTKinect) when present; otherwise the gesture
    marks of MSRC-12 cannot delimit a segment and the whole recording is returned once, labelled with its file
    stem. Segments whose time span holds no frame are left out.
    """
    seq = load(path, format, **options)
    return split_segments(seq, default_label=Path(path).stem)


def split_segments(seq: SkeletonSequence, default_label: str = "") -> list[tuple[str, SkeletonSequence]]:
    """Cut ``seq`` along ``seq.source["segments"]`` (label, t_start_s, t_end_s), both ends included."""
    segments = seq.source.get("segments")
    if not segments:
        return [(default_label, seq)]
    out = []
    for label, t0, t1 in segments:
        lo = int(np.searchsorted(seq.t, t0 - 1e-9, side="left"))
        hi = int(np.searchsorted(seq.t, t1 + 1e-9, side="right"))
        if hi > lo:
            out.append((label, seq.slice(lo, hi)))
    return out
