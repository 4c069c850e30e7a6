"""``foxglove[:PORT]``: a live sink that serves the robot's state to the Foxglove app over its WebSocket
protocol (``foxglove-sdk``), on 127.0.0.1.

It publishes the channels of :mod:`kinemimic.ros2.messages` (the same topics and ROS 2 types as an exported
bag, CDR-encoded with ``ros2msg`` schemas): ``/joint_states``, ``/tf``, the latched ``/tf_static`` and
``/robot_description`` (sent again whenever a client subscribes to them), ``/kinemimic/skeleton`` (when the
run has skeletons) and ``/kinemimic/balance/*``, stamped with the wall clock at each command's tick.

The server, the forward kinematics and the encoding run in a child process of their own, so they never hold
the loop's interpreter lock. ``send`` only copies the command (and the latest skeleton) into a shared one-slot
mailbox (latest wins: a command replaced before the child took it counts in ``replaced``); nothing is encoded
while no viewer subscribes (``unwatched``). The server keeps a bounded backlog per viewer and drops its oldest
messages for a viewer that does not keep up, so a slow, stalled or disconnected viewer costs the loop nothing.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import sys
import time
from typing import Any

import numpy as np

from kinemimic.errors import ConfigError, MissingExtraError
from kinemimic.motion import JointCommand
from kinemimic.robot.model import RobotModel
from kinemimic.skeleton import N_JOINTS, Skeleton

log = logging.getLogger(__name__)

DEFAULT_PORT = 8765
#: Messages the server holds for a client that does not read (per client; the oldest go first).
CLIENT_BACKLOG = 256
# On close the server stays up this long after the final pose, so that its writers hand the last messages to the
# viewers' sockets (the SDK has no flush; stopping at once can drop what is still queued).
LINGER_S = 0.3
START_TIMEOUT_S = 120.0

# The mailbox (shared doubles): the command's sequence number, time, stability, whether a skeleton comes
# with it, the stop flag, then q (n,), the skeleton's positions (60,) and states (20,).
_SEQ, _T, _STAB, _HAS_SKEL, _STOP, _HEAD = 0, 1, 2, 3, 4, 5
# The child's counters (shared int64): port, ready (1 ok, -1 failed), published, replaced, unwatched, errors.
_PORT, _READY, _PUBLISHED, _REPLACED, _UNWATCHED, _ERRORS = range(6)


class FoxgloveSink:
    """The Foxglove WebSocket server for ``robot`` on ``host:port`` (0: a free port; :attr:`port` is the one
    bound), in a child process. ``clock`` is the runtime's (its times are mapped to the wall clock once, at
    start). A port that cannot be bound, or a missing ``foxglove-sdk``, raises at construction."""

    def __init__(
        self,
        robot: RobotModel,
        port: int = DEFAULT_PORT,
        *,
        host: str = "127.0.0.1",
        clock: Any = None,
        name: str = "kinemimic",
    ) -> None:
        try:
            import foxglove  # noqa: F401  (checked here: the child imports it again)
        except ImportError:
            raise MissingExtraError("foxglove-sdk", "ros") from None
        self.robot = robot
        self.host = host
        now = clock.now() if clock is not None else time.perf_counter()
        self._wall_offset_ns = time.time_ns() - int(round(now * 1e9))
        ctx = mp.get_context("spawn")  # never fork a process that runs threads
        self._n = robot.n
        self._box = ctx.Array("d", _HEAD + robot.n + 3 * N_JOINTS + N_JOINTS, lock=False)
        self._counters = ctx.Array("q", 6, lock=False)
        self._lock = ctx.Lock()
        self._wake = ctx.Event()
        self._errors_rx, errors_tx = ctx.Pipe(duplex=False)
        self._proc = ctx.Process(
            target=_serve,
            args=(str(robot.profile_path), str(robot.mjcf_path), host, int(port), name, self._wall_offset_ns,
                  self._box, self._counters, self._lock, self._wake, errors_tx),
            name="kinemimic-foxglove",
            daemon=True,
        )  # fmt: skip
        self._proc.start()
        errors_tx.close()
        deadline = time.monotonic() + START_TIMEOUT_S
        while self._counters[_READY] == 0 and self._proc.is_alive() and time.monotonic() < deadline:
            time.sleep(0.02)
        if self._counters[_READY] != 1:
            why = self._errors_rx.recv() if self._errors_rx.poll(1.0) else "the server process did not start"
            self._proc.kill()
            raise ConfigError(f"sink foxglove:{port}: cannot serve on {host}:{port}: {why}")
        self.port = int(self._counters[_PORT])
        self.commands = 0
        self._seq = 0
        self._skeleton: Skeleton | None = None
        self._closed = False

    @property
    def url(self) -> str:
        """The address to give the Foxglove app (Open connection → Foxglove WebSocket)."""
        return f"ws://{self.host}:{self.port}"

    def stamp_ns(self, t: float) -> int:
        """The wall-clock stamp (ns) published for a command of runtime time ``t`` s."""
        return int(round(t * 1e9)) + self._wall_offset_ns

    @property
    def published(self) -> int:
        return int(self._counters[_PUBLISHED])

    @property
    def replaced(self) -> int:
        return int(self._counters[_REPLACED])

    @property
    def unwatched(self) -> int:
        return int(self._counters[_UNWATCHED])

    @property
    def errors(self) -> int:
        return int(self._counters[_ERRORS])

    # ------------------------------------------------------------------------------------ the loop's side

    def on_skeleton(self, skeleton: Skeleton) -> None:
        self._skeleton = skeleton

    def send(self, cmd: JointCommand, t_arrival: float | None) -> None:
        if self._closed:
            return
        self.commands += 1
        self._seq += 1
        n, box, sk = self._n, self._box, self._skeleton
        with self._lock:
            box[_T] = float(cmd.t)
            box[_STAB] = float(cmd.stability)
            box[_HEAD : _HEAD + n] = np.asarray(cmd.q, np.float64).tolist()
            if sk is not None:
                box[_HAS_SKEL] = 1.0
                box[_HEAD + n : _HEAD + n + 3 * N_JOINTS] = np.asarray(sk.positions, np.float64).ravel().tolist()
                box[_HEAD + n + 3 * N_JOINTS :] = np.asarray(sk.state, np.float64).tolist()
            box[_SEQ] = float(self._seq)
        self._wake.set()

    # ------------------------------------------------------------------------------------------ ending

    def close(self, timeout_s: float = 5.0) -> None:
        """Publish what is waiting (the final pose), then stop the server and its process."""
        if self._closed:
            return
        self._closed = True
        with self._lock:
            self._box[_STOP] = 1.0
        self._wake.set()
        self._proc.join(timeout_s)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join(1.0)

    def report(self) -> dict[str, Any]:
        return {
            "sink": "foxglove",
            "url": self.url,
            "commands": self.commands,
            "published": self.published,
            "replaced": self.replaced,
            "unwatched": self.unwatched,
            "errors": self.errors,
        }

    def __repr__(self) -> str:
        return f"FoxgloveSink({self.url!r})"


# ---------------------------------------------------------------------------------------------- the child


def _serve(
    profile: str, mjcf: str, host: str, port: int, name: str, wall_offset_ns: int, box: Any, counters: Any,
    lock: Any, wake: Any, errors: Any,
) -> None:  # fmt: skip
    """The child process: the server, the channels and the publisher loop (see the module docstring)."""
    try:
        pub = _Publisher(RobotModel.load(profile, mjcf=mjcf), host, port, name, wall_offset_ns, counters)
    except BaseException as exc:  # reported to the parent, which raises it as a one-line error
        errors.send((str(exc).strip().splitlines() or [type(exc).__name__])[0])
        counters[_READY] = -1
        return
    counters[_PORT] = pub.port
    counters[_READY] = 1
    n = pub.robot.n
    last_seq = 0
    try:
        while True:
            wake.wait(0.5)
            wake.clear()
            with lock:
                seq = int(box[_SEQ])
                stop = box[_STOP] != 0.0
                fresh = seq != last_seq
                if fresh:
                    t, stab, has_skel = box[_T], int(box[_STAB]), box[_HAS_SKEL] != 0.0
                    q = np.array(box[_HEAD : _HEAD + n])
                    P = np.array(box[_HEAD + n : _HEAD + n + 3 * N_JOINTS]).reshape(N_JOINTS, 3)
                    S = np.array(box[_HEAD + n + 3 * N_JOINTS :]).astype(np.int8)
            if fresh:
                counters[_REPLACED] += max(0, seq - last_seq - 1)
                last_seq = seq
                try:
                    pub.publish(JointCommand(t=t, q=q, stability=stab), Skeleton(t, P, S) if has_skel else None)
                except Exception as exc:  # a bad message must not end the view
                    counters[_ERRORS] += 1
                    if counters[_ERRORS] == 1:
                        print(f"kinemimic: foxglove sink: publishing failed: {exc}", file=sys.stderr, flush=True)
            elif pub.static_pending:
                pub.publish_static()
            if stop:
                time.sleep(LINGER_S)
                return
    finally:
        pub.stop()


class _Publisher:
    """The server and its channels, in the child process."""

    def __init__(self, robot: RobotModel, host: str, port: int, name: str, wall_offset_ns: int, counters: Any) -> None:
        import foxglove

        from kinemimic.ros2 import messages as M

        self.M = M
        self.robot = robot
        self.counters = counters
        self.wall_offset_ns = wall_offset_ns
        self.encoder = M.Ros2Encoder(robot)
        store = self.encoder.store
        self._ctx = foxglove.Context()
        self._channels: dict[str, Any] = {}
        for topic, (msgtype, _) in M.TOPICS.items():
            msgdef, _ = store.generate_msgdef(msgtype, ros_version=2)
            schema = foxglove.Schema(name=msgtype, encoding="ros2msg", data=msgdef.encode())
            self._channels[topic] = foxglove.Channel(topic, schema=schema, message_encoding="cdr", context=self._ctx)
        self.static_pending = True
        latched = (M.TF_STATIC, M.ROBOT_DESCRIPTION)
        pub = self

        class _Listener:
            def on_subscribe(self, client: Any, channel: Any) -> None:
                if channel.topic in latched:
                    pub.static_pending = True  # a new viewer of the latched topics gets them

            def on_unsubscribe(self, client: Any, channel: Any) -> None:
                pass

        self.server = foxglove.start_server(
            name=name, host=host, port=port, context=self._ctx, server_listener=_Listener(),
            message_backlog_size=CLIENT_BACKLOG,
        )  # fmt: skip
        self.port = int(self.server.port)
        self._camera: np.ndarray | None = None
        self._last_q: np.ndarray | None = None
        self._last_t: float | None = None

    def _stamp(self, t: float) -> int:
        return int(round(t * 1e9)) + self.wall_offset_ns

    def _log(self, topic: str, data: bytes, stamp: int) -> None:
        self._channels[topic].log(data, log_time=stamp)

    def publish_static(self) -> None:
        if self._last_t is None:
            return
        self.static_pending = False
        stamp = self._stamp(self._last_t)
        for topic, data in self.encoder.static(stamp, self._camera):
            self._log(topic, data, stamp)

    def publish(self, cmd: JointCommand, skeleton: Skeleton | None) -> None:
        M = self.M
        stamp = self._stamp(cmd.t)
        q = np.asarray(cmd.q, np.float64)
        qd = None
        if self._last_q is not None and self._last_t is not None and cmd.t > self._last_t:
            qd = (q - self._last_q) / (cmd.t - self._last_t)
        self._last_q, self._last_t = q, float(cmd.t)
        P = S = None
        if skeleton is not None:
            P, S = np.asarray(skeleton.positions), np.asarray(skeleton.state)
            if self._camera is None and skeleton.tracked:
                self._camera = M.camera_placement(P[None], S[None])
                self.static_pending = True
        if not any(ch.has_sinks() for ch in self._channels.values()):
            self.counters[_UNWATCHED] += 1  # nobody subscribed: nothing to encode
            return
        for topic, data in self.encoder.frame(stamp, q, qd, int(cmd.stability), P, S):
            self._log(topic, data, stamp)
        self.counters[_PUBLISHED] += 1
        if self.static_pending:
            self.publish_static()

    def stop(self) -> None:
        try:
            self.server.stop()
        except Exception as exc:
            log.debug("foxglove sink: stopping the server: %s", exc)


def make_sink(spec: str, target: str, robot: RobotModel, clock: Any = None) -> FoxgloveSink:
    """The sink of ``foxglove[:PORT]`` (``target`` the port text; default 8765); prints the address."""
    port = DEFAULT_PORT
    if target:
        try:
            port = int(target)
        except ValueError:
            port = -1
        if not 0 <= port <= 65535:
            raise ConfigError(f"sink {spec!r}: foxglove:PORT needs a port number 0-65535, got {target!r}")
    sink = FoxgloveSink(robot, port, clock=clock)
    print(f"kinemimic: Foxglove: open connection -> Foxglove WebSocket -> {sink.url}", file=sys.stderr, flush=True)
    return sink
