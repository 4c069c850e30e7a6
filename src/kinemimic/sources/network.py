"""Skeletons over UDP: one JSON datagram per sensor frame, schema ``kinemimic.skeleton`` version 1.

The schema is documented in ``docs/udp-schema.md``; in short::

    {"schema": "kinemimic.skeleton", "version": 1, "t": 12.345, "frame": 17,
     "bodies": [{"id": 1, "positions": [[x, y, z], ... 20 rows], "state": [2, 2, 1, ... 20 values]},
                {"id": 2, "joints": {"HIP_CENTER": [x, y, z], ...}, "state": {"HEAD": 1}}]}

Positions in metres in the Kinect camera frame of :mod:`kinemimic.skeleton` (x toward the sensor's left, y up,
z away from the sensor), joints named as :class:`~kinemimic.skeleton.Joint` (case and underscores free:
``HIP_CENTER``, ``HipCenter`` and ``hip_center`` are one joint). ``t`` is the sender's frame time (s).

:func:`decode_frame` validates a datagram and raises :class:`SchemaError` (with a short ``code``) for anything
wrong; :class:`UdpSource` counts each rejection by code in ``errors`` and goes on: a bad datagram never stops
the source. The listener binds 127.0.0.1 unless another host is asked for.
"""

from __future__ import annotations

import contextlib
import json
import math
import re
import socket
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from kinemimic.errors import ConfigError, KinemimicError
from kinemimic.skeleton import N_JOINTS, NOT_TRACKED, TRACKED, Joint, Skeleton
from kinemimic.sources.base import DEFAULT_QUEUE_FRAMES, ThreadedSource
from kinemimic.timing import Clock

__all__ = [
    "MAX_BODIES",
    "MAX_DATAGRAM_BYTES",
    "SCHEMA",
    "VERSION",
    "NetworkFrame",
    "SchemaError",
    "UdpSource",
    "decode_frame",
    "encode_frame",
    "parse_udp_address",
    "precheck",
]

SCHEMA = "kinemimic.skeleton"
VERSION = 1
#: Largest datagram accepted (bytes); longer ones are rejected as ``too_large``.
MAX_DATAGRAM_BYTES = 65536
#: Most bodies in one frame (a Kinect v1 tracks 6; MediaPipe as many as asked).
MAX_BODIES = 16
#: Most datagrams parsed a second (beyond :func:`precheck`); a sensor sends 15-60 frames a second.
MAX_DECODES_PER_S = 1000.0
#: Receive buffer asked of the OS (bytes), so that good frames behind a burst of junk are not lost.
RECEIVE_BUFFER_BYTES = 1 << 20
#: Largest coordinate magnitude accepted (m): anything farther is not a person in front of a sensor.
MAX_COORDINATE_M = 100.0

#: Most objects in a valid frame: the frame, and per body itself, "joints" and "state".
MAX_OBJECTS = 1 + 3 * MAX_BODIES
#: Most lists in a valid frame: "bodies", and per body "positions", its 20 rows and "state".
MAX_LISTS = 1 + (2 + N_JOINTS) * MAX_BODIES
#: Deepest nesting of a valid frame: frame { bodies [ body { positions [ row [ .
MAX_DEPTH = 5
# MAX_DEPTH + 1 opening brackets with nothing between them but other openings, keys and values that open no
# container and close none: a cheap bound that never rejects a frame of the schema (its depth is 5).
_TOO_DEEP = re.compile(rb"[\[{](?:[^\[\]{}]*[\[{]){%d}" % MAX_DEPTH)

_JOINT_KEYS = {j.name.replace("_", ""): j for j in Joint}


class SchemaError(KinemimicError):
    """A datagram that does not follow the schema; ``code`` names the kind of fault (for counting)."""

    def __init__(self, code: str, reason: str) -> None:
        self.code = code
        self.reason = reason
        super().__init__(f"{code}: {reason}")


@dataclass(frozen=True)
class NetworkFrame:
    """A decoded datagram: the sender's time ``t`` s, its ``frame`` number (or None) and the ``bodies``."""

    t: float
    frame: int | None
    bodies: tuple[Skeleton, ...]


def _reject_constant(name: str) -> float:
    raise SchemaError("not_finite", f"{name} is not a finite number")


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_number(v: Any) -> bool:
    return (isinstance(v, (int, float))) and not isinstance(v, bool)


def _joint_of(key: Any, where: str) -> Joint:
    if not isinstance(key, str):
        raise SchemaError("unknown_joint", f"{where}: joint names must be strings")
    j = _JOINT_KEYS.get(key.upper().replace("_", ""))
    if j is None:
        raise SchemaError("unknown_joint", f"{where}: unknown joint {key[:40]!r}")
    return j


def _point(v: Any, where: str) -> list[float]:
    if not (isinstance(v, list) and len(v) == 3 and all(_is_number(x) for x in v)):
        raise SchemaError("shape", f"{where}: a position must be [x, y, z] (3 numbers, m)")
    for x in v:
        if not math.isfinite(x):
            raise SchemaError("not_finite", f"{where}: a coordinate is not finite")
        if abs(x) > MAX_COORDINATE_M:
            raise SchemaError("range", f"{where}: coordinate {x} m is beyond ±{MAX_COORDINATE_M:g} m")
    return [float(x) for x in v]


def _state_value(v: Any, where: str) -> int:
    if not (_is_int(v) and NOT_TRACKED <= v <= TRACKED):
        raise SchemaError("state", f"{where}: a state must be 0 (not tracked), 1 (inferred) or 2 (tracked)")
    return int(v)


def _body(obj: Any, k: int, t: float) -> Skeleton:
    where = f"bodies[{k}]"
    if not isinstance(obj, dict):
        raise SchemaError("type", f"{where} must be an object")
    bid = obj.get("id")
    if not (_is_int(bid) and 0 <= bid < 2**31):
        raise SchemaError("type", f"{where}.id must be an integer in [0, 2^31)")
    has_p, has_j = "positions" in obj, "joints" in obj
    if has_p == has_j:
        raise SchemaError("shape", f'{where}: give exactly one of "positions" (20 rows) or "joints" (by name)')
    p = np.zeros((N_JOINTS, 3))
    state = np.full(N_JOINTS, NOT_TRACKED, dtype=np.int8)
    st_obj = obj.get("state")
    if has_p:
        rows = obj["positions"]
        if not (isinstance(rows, list) and len(rows) == N_JOINTS):
            raise SchemaError("shape", f"{where}.positions must be a list of {N_JOINTS} [x, y, z] rows")
        for i, row in enumerate(rows):
            p[i] = _point(row, f"{where}.positions[{i}]")
        if st_obj is None:
            state[:] = TRACKED
        elif isinstance(st_obj, list) and len(st_obj) == N_JOINTS:
            state[:] = [_state_value(v, f"{where}.state[{i}]") for i, v in enumerate(st_obj)]
        else:
            raise SchemaError("shape", f"{where}.state must be a list of {N_JOINTS} states (0, 1, 2)")
    else:
        joints = obj["joints"]
        if not isinstance(joints, dict) or len(joints) > N_JOINTS:
            raise SchemaError("shape", f"{where}.joints must be an object of at most {N_JOINTS} joints")
        for key, v in joints.items():
            j = _joint_of(key, f"{where}.joints")
            p[j] = _point(v, f"{where}.joints.{key}")
            state[j] = TRACKED
        if st_obj is not None:
            if not isinstance(st_obj, dict):
                raise SchemaError("shape", f'{where}.state must be an object (joint name: state) with "joints"')
            for key, v in st_obj.items():
                j = _joint_of(key, f"{where}.state")
                if state[j] == NOT_TRACKED and v != NOT_TRACKED:
                    raise SchemaError("state", f"{where}.state.{key}: state given for a joint with no position")
                state[j] = _state_value(v, f"{where}.state.{key}")
    return Skeleton(t, p, state, int(bid))


def precheck(data: bytes, max_bytes: int = MAX_DATAGRAM_BYTES) -> None:
    """Reject, before any parsing, a datagram whose parse could cost more than a valid frame's: longer than
    ``max_bytes``, more than :data:`MAX_BODIES` bodies (``"id"`` keys), more objects or lists than that many
    bodies can hold (:data:`MAX_OBJECTS`, :data:`MAX_LISTS`), or nested deeper than the schema
    (:data:`MAX_DEPTH`). Each test is one pass of C code over the bytes (``bytes.count``, a regex); a
    datagram that passes costs ``json.loads`` at most a bounded number of containers. SchemaError codes
    ``too_large`` (size, bodies, containers) and ``too_deep``."""
    if len(data) > max_bytes:
        raise SchemaError("too_large", f"datagram of {len(data)} bytes exceeds {max_bytes}")
    if data.count(b'"id"') > MAX_BODIES:
        raise SchemaError("too_large", f"more than {MAX_BODIES} bodies in one frame")
    if data.count(b"{") > MAX_OBJECTS or data.count(b"[") > MAX_LISTS:
        raise SchemaError("too_large", f"more objects or lists than {MAX_BODIES} bodies hold")
    if _TOO_DEEP.search(data) is not None:
        raise SchemaError("too_deep", f"nested deeper than {MAX_DEPTH} levels")


def decode_frame(data: bytes, max_bytes: int = MAX_DATAGRAM_BYTES) -> NetworkFrame:
    """Validate and decode one datagram (:func:`precheck` first); raises :class:`SchemaError` naming what is
    wrong."""
    precheck(data, max_bytes)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise SchemaError("not_json", "datagram is not UTF-8 text") from None
    try:
        obj = json.loads(text, parse_constant=_reject_constant)
    except SchemaError:
        raise
    except (ValueError, RecursionError):
        raise SchemaError("not_json", "datagram is not valid JSON") from None
    if not isinstance(obj, dict):
        raise SchemaError("type", "a frame must be a JSON object")
    if obj.get("schema") != SCHEMA:
        raise SchemaError("schema", f'"schema" must be {SCHEMA!r}')
    version = obj.get("version")
    if version != VERSION or not _is_int(version):
        raise SchemaError("version", f"unsupported version {version!r} (this reader knows {VERSION})")
    t = obj.get("t")
    if not _is_number(t):
        raise SchemaError("type", '"t" (s) must be a number')
    if not math.isfinite(t):
        raise SchemaError("not_finite", '"t" is not finite')
    frame = obj.get("frame")
    if frame is not None and not _is_int(frame):
        raise SchemaError("type", '"frame" must be an integer when given')
    bodies = obj.get("bodies")
    if not isinstance(bodies, list):
        raise SchemaError("type", '"bodies" must be a list (possibly empty)')
    if len(bodies) > MAX_BODIES:
        raise SchemaError("too_large", f"{len(bodies)} bodies in one frame; at most {MAX_BODIES}")
    out = tuple(_body(b, k, float(t)) for k, b in enumerate(bodies))
    ids = [b.body_id for b in out]
    if len(set(ids)) != len(ids):
        raise SchemaError("duplicate_id", f"body ids must differ within a frame, got {ids}")
    return NetworkFrame(float(t), frame, out)


def encode_frame(bodies: Sequence[Skeleton], t: float, frame: int | None = None, *, by_name: bool = False) -> bytes:
    """One datagram for ``bodies`` at sender time ``t`` s: ``positions``/``state`` lists, or with ``by_name``
    the ``joints`` object (only tracked or inferred joints) and a ``state`` object for the inferred ones."""
    out: list[dict[str, Any]] = []
    for b in bodies:
        if by_name:
            seen = [j for j in Joint if b.state[j] > NOT_TRACKED]
            out.append(
                {
                    "id": int(b.body_id),
                    "joints": {j.name: [round(float(x), 6) for x in b.positions[j]] for j in seen},
                    "state": {j.name: int(b.state[j]) for j in seen if b.state[j] != TRACKED},
                }
            )
        else:
            out.append(
                {
                    "id": int(b.body_id),
                    "positions": np.round(b.positions, 6).tolist(),
                    "state": [int(s) for s in b.state],
                }
            )
    msg: dict[str, Any] = {"schema": SCHEMA, "version": VERSION, "t": float(t), "bodies": out}
    if frame is not None:
        msg["frame"] = int(frame)
    return json.dumps(msg, separators=(",", ":")).encode("utf-8")


def parse_udp_address(target: str, spec: str | None = None) -> tuple[str, int]:
    """``"HOST:PORT"``, ``"[::1]:PORT"``, ``":PORT"`` or ``"PORT"`` → ``(host, port)``; the host defaults to
    127.0.0.1. ConfigError naming ``spec`` (or the target) when malformed."""
    name = spec if spec is not None else f"udp:{target}"
    if target.startswith("["):
        host, sep, port_s = target[1:].partition("]:")
        if not sep:
            raise ConfigError(f"source {name!r}: write an IPv6 address as [ADDR]:PORT")
    elif ":" in target:
        host, _, port_s = target.rpartition(":")
    else:
        host, port_s = "", target
    host = host or "127.0.0.1"
    try:
        port = int(port_s)
    except ValueError:
        raise ConfigError(f"source {name!r}: port {port_s!r} is not a number (udp:HOST:PORT)") from None
    if not 0 <= port <= 65535:
        raise ConfigError(f"source {name!r}: port {port} is out of range 0-65535")
    return host, port


class UdpSource(ThreadedSource):
    """Receives :func:`decode_frame` datagrams on ``host``:``port`` (port 0: an ephemeral port, see
    :attr:`address`). Each valid datagram becomes a frame (arrival stamped on ``clock``); each invalid one is
    counted in ``errors`` by its code and dropped. The socket is bound when the source is made (so a port in
    use fails at once, as :class:`~kinemimic.errors.ConfigError`).

    What any input can cost the loop is bounded: the socket is read in the source's own thread; a datagram is
    :func:`precheck`-ed (a few passes of C code) before it is parsed; at most ``max_decodes_per_s`` datagrams
    a second are parsed (a sensor sends 15-60; the rest of a flood is counted as ``over_budget`` and
    dropped); decoded frames wait in the bounded latest-wins queue the loop drains each tick."""

    name = "udp"

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 0,
        *,
        max_bytes: int = MAX_DATAGRAM_BYTES,
        max_decodes_per_s: float = MAX_DECODES_PER_S,
        clock: Clock | None = None,
        queue_frames: int = DEFAULT_QUEUE_FRAMES,
    ) -> None:
        super().__init__(clock, queue_frames)
        if not max_decodes_per_s > 0:
            raise ConfigError(f"max_decodes_per_s={max_decodes_per_s}: must be > 0")
        self.max_bytes = int(max_bytes)
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        self._sock = socket.socket(family, socket.SOCK_DGRAM)
        try:
            self._sock.bind((host, port))
        except OSError as exc:
            self._sock.close()
            raise ConfigError(f"source udp:{host}:{port}: cannot listen: {exc.strerror or exc}") from None
        with contextlib.suppress(OSError):  # room for good frames behind a burst of junk (capped by the OS)
            self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER_BYTES)
        self._sock.settimeout(0.1)
        self.address: tuple[str, int] = self._sock.getsockname()[:2]
        self.last_sender_t: float | None = None
        self.max_decodes_per_s = float(max_decodes_per_s)
        self._tokens = self.max_decodes_per_s / 10.0
        self._t_tokens: float | None = None

    def _produce(self) -> None:
        bufsize = self.max_bytes + 1  # one byte more, so an oversize datagram is seen as such
        while not self.stopping:
            try:
                data, _ = self._sock.recvfrom(bufsize)
            except TimeoutError:
                continue
            except OSError:
                if self.stopping:
                    return
                raise
            t_arrival = self.clock.now()
            try:
                precheck(data, self.max_bytes)
                if not self._take_token(t_arrival):
                    self.errors["over_budget"] += 1
                    continue
                frame = decode_frame(data, self.max_bytes)
            except SchemaError as exc:
                self.errors[exc.code] += 1
                continue
            self.last_sender_t = frame.t
            self._publish(frame.bodies, t_arrival)

    def _take_token(self, now: float) -> bool:
        """The decode budget: ``max_decodes_per_s`` datagrams a second, bursts of a tenth of a second."""
        rate = self.max_decodes_per_s
        if self._t_tokens is not None:
            self._tokens = min(rate / 10.0, self._tokens + (now - self._t_tokens) * rate)
        self._t_tokens = now
        if self._tokens < 1.0:
            return False
        self._tokens -= 1.0
        return True

    def _release(self) -> None:
        self._sock.close()
