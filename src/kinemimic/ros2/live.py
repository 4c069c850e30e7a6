"""``foxglove[:PORT]``: a live sink that serves the robot's state to the Foxglove app over its WebSocket
protocol (``foxglove-sdk``), on 127.0.0.1.

It publishes the channels of :mod:`kinemimic.ros2.messages` (the same topics and ROS 2 types as an exported
bag, CDR-encoded with ``ros2msg`` schemas): ``/joint_states``, ``/tf``, the latched ``/tf_static`` and
``/robot_description`` (sent again whenever a client subscribes to them), ``/kinemimic/skeleton`` (when the
run has skeletons) and ``/kinemimic/balance/*``, stamped with the wall clock at each command's tick.

``send`` never blocks the loop: it puts the command in a one-slot mailbox (latest wins; a command replaced
before it was published counts in ``replaced``) and a publisher thread encodes and logs it (nothing is encoded
while no viewer subscribes: ``unwatched``). The server keeps a
bounded backlog per client and drops the oldest data for a client that does not keep up, so a slow or
stalled viewer costs the loop nothing.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Any

import numpy as np

from kinemimic.errors import ConfigError, MissingExtraError
from kinemimic.motion import JointCommand
from kinemimic.robot.model import RobotModel
from kinemimic.ros2 import messages as M
from kinemimic.skeleton import Skeleton

log = logging.getLogger(__name__)

DEFAULT_PORT = 8765
#: Messages the server holds for a client that does not read (per client; the oldest go first).
CLIENT_BACKLOG = 256


class FoxgloveSink:
    """The Foxglove WebSocket server for ``robot`` on ``host:port`` (0: a free port; :attr:`port` is the one
    bound). ``clock`` is the runtime's (its times are mapped to the wall clock once, at start)."""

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
            import foxglove
        except ImportError:
            raise MissingExtraError("foxglove-sdk", "ros") from None
        self.robot = robot
        self.encoder = M.Ros2Encoder(robot)  # used on the publisher thread only
        store = self.encoder.store
        self._ctx = foxglove.Context()
        self._channels: dict[str, Any] = {}
        for topic, (msgtype, _) in M.TOPICS.items():
            msgdef, _ = store.generate_msgdef(msgtype, ros_version=2)
            schema = foxglove.Schema(name=msgtype, encoding="ros2msg", data=msgdef.encode())
            self._channels[topic] = foxglove.Channel(topic, schema=schema, message_encoding="cdr", context=self._ctx)
        self._static_pending = threading.Event()
        self._static_pending.set()
        sink = self

        class _Listener:
            def on_subscribe(self, client: Any, channel: Any) -> None:
                if channel.topic in (M.TF_STATIC, M.ROBOT_DESCRIPTION):
                    sink._static_pending.set()
                    sink._wake.set()

            def on_unsubscribe(self, client: Any, channel: Any) -> None:
                pass

        try:
            self.server = foxglove.start_server(
                name=name, host=host, port=port, context=self._ctx, server_listener=_Listener(),
                message_backlog_size=CLIENT_BACKLOG,
            )  # fmt: skip
        except Exception as exc:  # the port is taken, ...
            raise ConfigError(f"sink foxglove:{port}: cannot serve on {host}:{port}: {exc}") from None
        self.host = host
        self.port = int(self.server.port)
        now = clock.now() if clock is not None else time.perf_counter()
        self._wall_offset_ns = time.time_ns() - int(round(now * 1e9))
        self.commands = 0
        self.published = 0
        self.replaced = 0
        self.errors = 0
        self.unwatched = 0
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._slot: tuple[JointCommand, Skeleton | None] | None = None
        self._skeleton: Skeleton | None = None
        self._camera: np.ndarray | None = None
        self._last_q: np.ndarray | None = None
        self._last_t: float | None = None
        self._stop = False
        self._thread = threading.Thread(target=self._main, name="kinemimic-foxglove", daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        """The address to give the Foxglove app (Open connection → Foxglove WebSocket)."""
        return f"ws://{self.host}:{self.port}"

    def stamp_ns(self, t: float) -> int:
        """The wall-clock stamp (ns) published for a command of runtime time ``t`` s."""
        return int(round(t * 1e9)) + self._wall_offset_ns

    # ------------------------------------------------------------------------------------ the loop's side

    def on_skeleton(self, skeleton: Skeleton) -> None:
        self._skeleton = skeleton

    def send(self, cmd: JointCommand, t_arrival: float | None) -> None:
        with self._lock:
            self.commands += 1
            if self._slot is not None:
                self.replaced += 1
            self._slot = (cmd, self._skeleton)
        self._wake.set()

    # ------------------------------------------------------------------------------------ the publisher

    def _main(self) -> None:
        while True:
            self._wake.wait()
            self._wake.clear()
            with self._lock:
                item, self._slot = self._slot, None
                stop = self._stop
            try:
                if item is not None:
                    self._publish(*item)
                if self._static_pending.is_set() and self._last_t is not None:
                    self._static_pending.clear()
                    self._publish_static(self.stamp_ns(self._last_t))
            except Exception:  # never let a bad message end the thread silently
                self.errors += 1
                if self.errors == 1:
                    log.exception("foxglove sink: publishing failed")
            if stop:
                return

    def _log(self, topic: str, data: bytes, stamp: int) -> None:
        self._channels[topic].log(data, log_time=stamp)

    def _publish_static(self, stamp: int) -> None:
        for topic, data in self.encoder.static(stamp, self._camera):
            self._log(topic, data, stamp)

    def _publish(self, cmd: JointCommand, skeleton: Skeleton | None) -> None:
        stamp = self.stamp_ns(cmd.t)
        q = np.asarray(cmd.q, np.float64)
        qd = None
        if self._last_q is not None and self._last_t is not None and cmd.t > self._last_t:
            qd = (q - self._last_q) / (cmd.t - self._last_t)
        first = self._last_t is None
        self._last_q, self._last_t = q, float(cmd.t)
        P = S = None
        if skeleton is not None:
            P, S = np.asarray(skeleton.positions), np.asarray(skeleton.state)
            if self._camera is None and skeleton.tracked:
                self._camera = M.camera_placement(P[None], S[None])
                self._static_pending.set()
        if first:
            self._static_pending.set()
        if not any(ch.has_sinks() for ch in self._channels.values()):
            self.unwatched += 1  # nobody subscribed: nothing to encode
            return
        for topic, data in self.encoder.frame(stamp, q, qd, int(cmd.stability), P, S):
            self._log(topic, data, stamp)
        self.published += 1
        if self._static_pending.is_set():
            self._static_pending.clear()
            self._publish_static(stamp)

    # ------------------------------------------------------------------------------------------ ending

    def close(self, timeout_s: float = 2.0) -> None:
        """Publish what is waiting (the final pose), then stop the server."""
        with self._lock:
            if self._stop:
                return
            self._stop = True
        self._wake.set()
        self._thread.join(timeout_s)
        try:
            self.server.stop()
        except Exception as exc:
            log.debug("foxglove sink: stopping the server: %s", exc)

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


def make_sink(spec: str, target: str, robot: RobotModel, clock: Any = None) -> FoxgloveSink:
    """The sink of ``foxglove[:PORT]`` (``target`` the port text; default 8765); prints the address."""
    import sys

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
