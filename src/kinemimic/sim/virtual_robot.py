"""The virtual robot: the MuJoCo physics robot behind a serial device, decoding the frames a live run sends.

:class:`VirtualRobot` opens a serial device (any pyserial URL or device path, e.g. one end of a
``socat`` pty pair) or creates its own pseudo-terminal (``port="pty"``: the run opens the slave path, which
the robot publishes through ``on_port``, a ``port_file`` and optionally a symlink ``link_path``). A reader
thread decodes the bytes with the protocol's streaming decoder (CRC errors and malformed frames are counted
and skipped); the physics steps at 50 Hz on absolute deadlines, each step commanding the newest decoded
target, which the servos hold between frames as hobby servos do. A run ends after ``duration_s``, on
:meth:`VirtualRobot.stop` (the command wires SIGINT and SIGTERM to it), or when the other side has hung up
for longer than ``grace_s`` (only counted once it had connected). :meth:`VirtualRobot.replug` drops the
connection and, for an own pty, makes a new one (re-pointing ``link_path``): a robot that goes away and comes
back, to exercise the sender's reconnect.

:class:`LivePhysics` is the stepping part on its own (also used by :class:`kinemimic.sinks.SimSink`): a
:class:`~kinemimic.sim.physics.Simulation` driven one control step at a time towards the latest target, with
its fall state, largest tilt, least COM margin and IMU reading.

Decoded frames can be kept and written to a log (``.npz``): ``t`` (F,) s (arrival, ``time.perf_counter``
time base, shared by the processes of one machine), ``seq`` (F,) int64 (native sequence numbers, -1 for
formats without), ``q`` (F, n) rad (the servo targets after each frame), ``joint_names``, the counters, and
``replug_index`` / ``replug_t`` (the frame count and time at each :meth:`~VirtualRobot.replug`).
"""

from __future__ import annotations

import contextlib
import errno
import json
import logging
import math
import os
import select
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kinemimic.atomic import atomic_path
from kinemimic.calibration import Calibration
from kinemimic.errors import ConfigError, LinkError
from kinemimic.robot.model import RobotModel
from kinemimic.servo import Decoder, ServoMap, ServoProtocol, make_protocol
from kinemimic.sim.physics import CONTROL_DT, Simulation

__all__ = ["LOG_FORMAT_VERSION", "LivePhysics", "VirtualRobot", "VirtualRobotResult", "load_log"]

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]

LOG_FORMAT_VERSION = 1
PTY = "pty"
#: The intended tilt and the COM margin are updated every this many steps (each costs about a step).
_CHECK_EVERY = 5


class LivePhysics:
    """A :class:`Simulation` stepped live: :meth:`set_target` (any thread) stores the servo targets (n,) rad,
    :meth:`step` commands the newest one and advances ``dt_s`` s of physics (the servos hold a target until
    the next). Tracks ``fell`` (and ``fall_time_s``, physics time), the largest torso tilt, the least COM
    margin, and the simulated IMU's inclination. The robot model must not be shared with another thread."""

    def __init__(self, robot: RobotModel, seed: int = 0, backlash: bool = True, dt_s: float = CONTROL_DT) -> None:
        if not dt_s > 0:
            raise ConfigError(f"physics step dt_s={dt_s}: must be > 0 s")
        self.robot = robot
        self.sim = Simulation(robot, seed=seed, backlash=backlash)
        self.dt_s = float(dt_s)
        self.steps = 0
        self.fell = False
        self.fall_time_s: float | None = None
        self.max_tilt_rad = 0.0
        self.min_com_margin_m = math.inf
        self._lock = threading.Lock()
        self._target = np.array(robot.standing_q, dtype=np.float64)
        self._imu = (0.0, 0.0)
        self._up: FloatArray | None = None
        self._gyro: FloatArray | None = None

    def set_target(self, q_rad: ArrayLike) -> None:
        q = np.array(q_rad, dtype=np.float64)
        if q.shape != (self.robot.n,):
            raise ValueError(f"servo targets must have shape ({self.robot.n},), got {q.shape}")
        if not np.all(np.isfinite(q)):
            return  # a servo ignores a command it cannot read
        with self._lock:
            self._target = q

    @property
    def target(self) -> FloatArray:
        with self._lock:
            return self._target.copy()

    def step(self) -> None:
        with self._lock:
            q = self._target
        sim = self.sim
        sim.command(q)
        check = self.steps % _CHECK_EVERY == 0
        if check:
            sim.set_intended_tilt(q)
        sim.advance(self.dt_s)
        self.steps += 1
        self.max_tilt_rad = max(self.max_tilt_rad, sim.tilt())
        if check:
            m = sim.com_margin()
            if math.isfinite(m):
                self.min_com_margin_m = min(self.min_com_margin_m, m)
        if not self.fell and sim.fallen():
            self.fell = True
            self.fall_time_s = round(sim.time, 4)
        imu = sim.imu_inclination()
        up = sim.imu_up()
        gyro = sim.gyro()
        with self._lock:
            self._imu = imu
            self._up = up
            self._gyro = gyro

    def imu_rp(self) -> tuple[float, float]:
        """Roll and pitch (rad) of the torso as of the latest step."""
        with self._lock:
            return self._imu

    def up_torso(self) -> FloatArray | None:
        """The world's up (3,) in the torso frame as of the latest step (None before the first)."""
        with self._lock:
            return None if self._up is None else self._up.copy()

    def gyro(self) -> FloatArray | None:
        """The torso's angular velocity (3,) rad/s in its frame as of the latest step (None before the first)."""
        with self._lock:
            return None if self._gyro is None else self._gyro.copy()

    def summary(self) -> dict[str, Any]:
        return {
            "fell": self.fell,
            "fall_time_s": self.fall_time_s,
            "sim_time_s": round(self.sim.time, 3),
            "steps": self.steps,
            "max_tilt_deg": round(math.degrees(self.max_tilt_rad), 3),
            "min_com_margin_m": (round(self.min_com_margin_m, 5) if math.isfinite(self.min_com_margin_m) else None),
        }


@dataclass(frozen=True)
class VirtualRobotResult:
    """How a virtual robot's run ended: ``reason`` ``"duration"``, ``"stop"`` or ``"hangup"``; its summary."""

    reason: str
    summary: dict[str, Any]


class VirtualRobot:
    """A simulated robot behind a serial device (see the module docstring).

    ``robot``: the model (the robot gets its own copy for the physics thread). ``protocol``: a name of
    :data:`~kinemimic.servo.PROTOCOL_NAMES` or a :class:`ServoProtocol`. ``port``: ``"pty"`` (make a pty
    pair) or a device / pyserial URL. ``calibration``: the simulated robot's servo horn offsets (decoded
    angles are ``q = sign (a - offset) - c``); None: an ideal robot. ``grace_s``: how long the other side
    may be gone before the run ends. ``keep_log``: keep every decoded frame for :meth:`save_log`.
    ``on_port(path)`` is called with the path to connect to, at :meth:`open` and after every :meth:`replug`.
    ``replug_down_s``: how long a :meth:`replug` keeps the robot away.
    """

    def __init__(
        self,
        robot: RobotModel,
        protocol: str | ServoProtocol = "native",
        port: str = PTY,
        *,
        baud: int = 115200,
        calibration: Calibration | ArrayLike | None = None,
        seed: int = 0,
        backlash: bool = True,
        rate_hz: float = 50.0,
        grace_s: float = 2.0,
        link_path: str | Path | None = None,
        port_file: str | Path | None = None,
        keep_log: bool = False,
        on_port: Callable[[str], None] | None = None,
        replug_down_s: float = 0.0,
    ) -> None:
        if not (rate_hz > 0 and math.isfinite(rate_hz)):
            raise ConfigError(f"virtual robot: rate {rate_hz} Hz must be positive")
        if not grace_s >= 0:
            raise ConfigError(f"--grace {grace_s}: must be >= 0 s")
        if port == PTY and not hasattr(os, "openpty"):
            raise ConfigError("--port pty: this platform has no pseudo-terminals; give a serial device")
        if not replug_down_s >= 0:
            raise ConfigError(f"--replug-down {replug_down_s}: must be >= 0 s")
        if link_path is not None and port != PTY:
            raise ConfigError("--link: only with --port pty (the robot re-points it to its own pty)")
        self.robot = RobotModel(robot.profile_path, robot.profile)
        self.protocol = make_protocol(protocol) if isinstance(protocol, str) else protocol
        self.servo_map = ServoMap.from_profile(self.robot.profile["joints"])
        if isinstance(calibration, Calibration):
            cal: FloatArray | None = calibration.as_array(self.robot.joint_names)
        else:
            cal = None if calibration is None else np.asarray(calibration, dtype=np.float64)
        self.calibration = cal
        self.port = port
        self.baud = int(baud)
        self.rate_hz = float(rate_hz)
        self.grace_s = float(grace_s)
        self.link_path = None if link_path is None else Path(link_path)
        self.port_file = None if port_file is None else Path(port_file)
        self.keep_log = keep_log
        self.on_port = on_port
        self.replug_down_s = float(replug_down_s)
        self.physics = LivePhysics(self.robot, seed=seed, backlash=backlash, dt_s=1.0 / self.rate_hz)
        self.decoder: Decoder = self.protocol.decoder(self.servo_map, self.calibration)
        self._retired = {"frames": 0, "crc_errors": 0, "bad_frames": 0, "skipped_bytes": 0}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._replug = threading.Event()
        self._reader: threading.Thread | None = None
        self._master: int | None = None
        self._serial: Any = None
        self.device: str | None = None  # the pty slave path, or the device opened
        self._target = np.array(self.robot.standing_q, dtype=np.float64)
        self._ever_connected = False
        self._gone_since: float | None = None
        self.hangups = 0
        self.replugs = 0
        self.reader_error: str | None = None
        self._t_start: float | None = None
        self._t_end: float | None = None
        self._last_seq: int | None = None
        self.seq_gaps = 0
        self.frames_missing = 0
        self._log_t: list[float] = []
        self._log_seq: list[int] = []
        self._log_q: list[FloatArray] = []
        self._replug_index: list[int] = []
        self._replug_t: list[float] = []

    # --------------------------------------------------------------------------------------------- the port

    def open(self) -> str:
        """Open the device (or make the pty) and start the reader; the path the sender should open."""
        if self._reader is not None:
            return self.connect_path
        if self.port == PTY:
            self._make_pty()
        else:
            self._open_serial(first=True)
        self._reader = threading.Thread(target=self._read_main, name="kinemimic-virtual-robot-reader", daemon=True)
        self._reader.start()
        return self.connect_path

    @property
    def connect_path(self) -> str:
        """What a sender opens: the symlink when there is one, else the device."""
        if self.link_path is not None:
            return str(self.link_path)
        return self.device or self.port

    def _make_pty(self) -> None:
        import tty

        master, slave = os.openpty()
        try:
            tty.setraw(slave)  # binary frames must pass untouched (no echo, no CR/LF translation)
            path = os.ttyname(slave)
        finally:
            os.close(slave)  # the sender holds the slave; with none open, reads give EIO: a hang-up
        os.set_blocking(master, False)
        self._master = master
        self.device = path
        if self.link_path is not None:
            tmp = self.link_path.with_name(f".{self.link_path.name}.new")
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
            tmp.symlink_to(path)
            os.replace(tmp, self.link_path)
        self._announce()

    def _announce(self) -> None:
        path = self.connect_path
        if self.port_file is not None:
            with atomic_path(self.port_file) as tmp:
                tmp.write_text(path + "\n", encoding="utf-8")
        if self.on_port is not None:
            self.on_port(path)

    def _open_serial(self, first: bool = False) -> bool:
        import serial

        try:
            self._serial = serial.serial_for_url(self.port, baudrate=self.baud, timeout=0.05)
        except ValueError as exc:
            raise ConfigError(f"--port {self.port}: {exc}") from None
        except (serial.SerialException, OSError) as exc:
            if first:
                reason = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
                raise LinkError(f"cannot open serial device {self.port}: {reason}") from None
            return False
        self.device = self.port
        if first:
            self._announce()
        return True

    def _close_port(self) -> None:
        if self._master is not None:
            with contextlib.suppress(OSError):
                os.close(self._master)
            self._master = None
        if self._serial is not None:
            with contextlib.suppress(Exception):
                self._serial.close()
            self._serial = None

    def replug(self, down_s: float | None = None) -> None:
        """Drop the connection (thread-safe, signal-safe; done by the reader thread at once) and come back
        after ``down_s`` s (default ``replug_down_s``): an own pty is closed, ``link_path`` removed meanwhile
        (a sender cannot open a stale or reused pty), then a new pty is made and ``link_path`` re-pointed; a
        device is closed and reopened."""
        if down_s is not None:
            if not down_s >= 0:
                raise ConfigError(f"replug: down_s={down_s} must be >= 0 s")
            self.replug_down_s = float(down_s)
        self._replug.set()

    def stop(self) -> None:
        """End :meth:`run` (thread-safe, signal-safe)."""
        self._stop.set()

    # ------------------------------------------------------------------------------------------- the reader

    def _read_main(self) -> None:
        try:
            while not self._stop.is_set():
                if self._replug.is_set():
                    self._replug.clear()
                    self._do_replug()
                data = self._read_some()
                if data:
                    self._feed(data)
        except Exception as exc:  # keep the reason; the run goes on holding the last target
            log.exception("virtual robot reader failed")
            self.reader_error = f"{type(exc).__name__}: {exc}"
        finally:
            self._close_port()

    def _read_some(self) -> bytes:
        if self._master is not None:
            fd = self._master
            ready, _, _ = select.select([fd], [], [], 0.02)
            if not ready:
                return b""
            try:
                data = os.read(fd, 1 << 16)
            except BlockingIOError:
                return b""
            except OSError as exc:
                if exc.errno != errno.EIO:
                    raise
                self._peer_gone()  # no sender has the slave open
                self._stop.wait(0.01)
                return b""
            if not data:
                self._peer_gone()
                self._stop.wait(0.01)
            return data
        if self._serial is None:
            if not self._open_serial():
                self._peer_gone()
                self._stop.wait(0.2)
                return b""
        import serial

        try:
            return bytes(self._serial.read(4096))
        except (serial.SerialException, OSError):
            self._peer_gone()
            self._close_port()
            return b""

    def _peer_gone(self) -> None:
        with self._lock:
            if self._ever_connected and self._gone_since is None:
                self._gone_since = time.perf_counter()
                self.hangups += 1

    def _do_replug(self) -> None:
        with self._lock:
            self.replugs += 1
            self._replug_index.append(self._frames_total())
            self._replug_t.append(time.perf_counter())
            self._gone_since = None  # the robot's own absence is no hang-up of the sender
        self._close_port()
        self._retire_decoder()
        if self.port == PTY and self.link_path is not None:
            with contextlib.suppress(FileNotFoundError):
                self.link_path.unlink()
        if self.replug_down_s > 0 and self._stop.wait(self.replug_down_s):
            return
        if self.port == PTY:
            self._make_pty()
        else:
            self._open_serial()
        with self._lock:
            if self._ever_connected:
                self._gone_since = time.perf_counter()  # the grace period starts when the robot is back

    def _retire_decoder(self) -> None:
        """A fresh decoder for a new connection (a partial frame of the old one must not meet the new bytes);
        the counters carry over."""
        d = self.decoder
        for key in self._retired:
            self._retired[key] += int(getattr(d, key))
        self._retired["skipped_bytes"] += d.pending_bytes
        self.decoder = self.protocol.decoder(self.servo_map, self.calibration)

    def _frames_total(self) -> int:
        return self._retired["frames"] + self.decoder.frames

    def _feed(self, data: bytes) -> None:
        t = time.perf_counter()
        frames = self.decoder.feed(data)
        with self._lock:
            self._ever_connected = True
            self._gone_since = None
            for f in frames:
                self._target = f.update(self._target)
                if f.seq is not None:
                    if self._last_seq is not None and f.seq != (self._last_seq + 1) & 0xFFFF:
                        self.seq_gaps += 1
                        self.frames_missing += (f.seq - self._last_seq - 1) & 0xFFFF
                    self._last_seq = f.seq
                if self.keep_log:
                    self._log_t.append(t)
                    self._log_seq.append(-1 if f.seq is None else int(f.seq))
                    self._log_q.append(self._target.copy())
            target = self._target
        if frames:
            self.physics.set_target(target)

    # ---------------------------------------------------------------------------------------------- the run

    def run(self, duration_s: float | None = None) -> VirtualRobotResult:
        """Open the port if needed and step the physics at ``rate_hz`` on the real clock (absolute deadlines)
        until ``duration_s`` s pass, :meth:`stop`, or a hang-up longer than ``grace_s``; close the port."""
        if duration_s is not None and not duration_s >= 0:
            raise ConfigError(f"--duration {duration_s}: must be >= 0 s")
        self.open()
        period = 1.0 / self.rate_hz
        now = time.perf_counter
        t0 = self._t_start = now()
        k = 0
        reason = "stop"
        try:
            while not self._stop.is_set():
                if duration_s is not None and now() - t0 >= duration_s:
                    reason = "duration"
                    break
                with self._lock:
                    gone = self._gone_since
                if gone is not None and now() - gone > self.grace_s:
                    reason = "hangup"
                    break
                if self._reader is not None and not self._reader.is_alive():
                    reason = "reader_failed"
                    break
                self.physics.step()
                k = max(k + 1, math.floor((now() - t0) / period))  # late: skip, do not catch up
                delay = t0 + k * period - now()
                if delay > 0:
                    self._stop.wait(delay)
        finally:
            self._t_end = now()
            self._stop.set()
            if self._reader is not None:
                self._reader.join(2.0)
            self._close_port()
            self._cleanup_link()
        return VirtualRobotResult(reason, self.summary(reason))

    def _cleanup_link(self) -> None:
        if self.link_path is not None and self.link_path.is_symlink() and self.device is not None:
            with contextlib.suppress(OSError):
                if os.readlink(self.link_path) == self.device:
                    self.link_path.unlink()

    # ------------------------------------------------------------------------------------------- reporting

    def counters(self) -> dict[str, int]:
        """Decoder counters over every connection: frames, crc_errors, bad_frames, skipped_bytes."""
        d = self.decoder
        return {k: self._retired[k] + int(getattr(d, k)) for k in self._retired}

    def summary(self, reason: str | None = None) -> dict[str, Any]:
        t_end = self._t_end if self._t_end is not None else time.perf_counter()
        duration = 0.0 if self._t_start is None else t_end - self._t_start
        with self._lock:
            extra = {
                "last_seq": self._last_seq,
                "seq_gaps": self.seq_gaps,
                "frames_missing": self.frames_missing,
                "hangups": self.hangups,
                "replugs": self.replugs,
            }
        out: dict[str, Any] = {
            "reason": reason,
            "port": self.connect_path,
            "device": self.device,
            "protocol": self.protocol.name,
            **self.counters(),
            **extra,
            "duration_s": round(duration, 3),
            **self.physics.summary(),
        }
        if self.reader_error is not None:
            out["reader_error"] = self.reader_error
        return out

    def save_log(self, path: str | Path) -> Path:
        """Write the decoded frames (needs ``keep_log``) to ``path`` (.npz), atomically."""
        if not self.keep_log:
            raise ConfigError("virtual robot: the frame log was not kept (keep_log=False)")
        with self._lock:
            n = self.robot.n
            t = np.array(self._log_t, dtype=np.float64)
            seq = np.array(self._log_seq, dtype=np.int64)
            q = np.array(self._log_q, dtype=np.float64).reshape(-1, n)
            ri = np.array(self._replug_index, dtype=np.int64)
            rt = np.array(self._replug_t, dtype=np.float64)
        path = Path(path)
        summary = json.dumps(self.summary(), default=float)
        with atomic_path(path, suffix=".npz") as tmp, tmp.open("wb") as fh:
            np.savez_compressed(
                fh,
                format_version=np.int64(LOG_FORMAT_VERSION),
                t=t,
                seq=seq,
                q=q,
                joint_names=np.array(self.robot.joint_names, dtype=str),
                robot=np.array(self.robot.name),
                protocol=np.array(self.protocol.name),
                replug_index=ri,
                replug_t=rt,
                summary=np.array(summary),
            )
        return path


def load_log(path: str | Path) -> dict[str, Any]:
    """Read a virtual robot's frame log: ``t``, ``seq``, ``q``, ``joint_names``, ``replug_index``,
    ``replug_t`` and ``summary`` (a dict)."""
    from kinemimic.errors import InputFormatError

    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError) as exc:
        raise InputFormatError(path, None, f"not a virtual robot log ({exc})") from None
    if int(data.get("format_version", -1)) != LOG_FORMAT_VERSION:
        raise InputFormatError(path, None, f"log format_version must be {LOG_FORMAT_VERSION}")
    out: dict[str, Any] = {k: data[k] for k in ("t", "seq", "q", "replug_index", "replug_t")}
    out["joint_names"] = tuple(str(n) for n in data["joint_names"])
    out["summary"] = json.loads(str(data["summary"]))
    return out
