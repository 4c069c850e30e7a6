"""The UDP skeleton source: the JSON schema (both body forms), its validation, and real datagrams on
127.0.0.1."""

from __future__ import annotations

import json
import socket
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from kinemimic.errors import ConfigError
from kinemimic.skeleton import INFERRED, N_JOINTS, NOT_TRACKED, TRACKED, Joint, Skeleton
from kinemimic.sources.live import parse_source
from kinemimic.sources.network import (
    SCHEMA,
    VERSION,
    SchemaError,
    UdpSource,
    decode_frame,
    encode_frame,
    parse_udp_address,
)


def body(body_id: int = 1, x: float = 0.0) -> Skeleton:
    p = np.zeros((N_JOINTS, 3))
    p[:, 0] = x + np.linspace(-0.2, 0.2, N_JOINTS)
    p[:, 1] = np.linspace(-0.9, 0.7, N_JOINTS)
    p[:, 2] = 2.5
    st_ = np.full(N_JOINTS, TRACKED, np.int8)
    st_[Joint.FOOT_LEFT] = INFERRED
    st_[Joint.FOOT_RIGHT] = NOT_TRACKED
    p[Joint.FOOT_RIGHT] = 0.0
    return Skeleton(1.0, p, st_, body_id)


def msg(**over) -> dict:
    m = {
        "schema": SCHEMA,
        "version": VERSION,
        "t": 12.5,
        "frame": 3,
        "bodies": [{"id": 1, "positions": [[0.1, 0.2, 2.0]] * N_JOINTS, "state": [2] * N_JOINTS}],
    }
    m.update(over)
    return m


def enc(m) -> bytes:
    return json.dumps(m).encode()


# ------------------------------------------------------------------------------------------------------------
# The schema.


@pytest.mark.parametrize("by_name", [False, True])
def test_round_trip_both_forms(by_name: bool) -> None:
    bodies = [body(1), body(7, x=1.2)]
    f = decode_frame(encode_frame(bodies, 3.25, frame=9, by_name=by_name))
    assert f.t == 3.25 and f.frame == 9
    assert [b.body_id for b in f.bodies] == [1, 7]
    for a, b in zip(bodies, f.bodies, strict=True):
        np.testing.assert_allclose(b.positions, a.positions, atol=1e-6)
        np.testing.assert_array_equal(b.state, a.state)
        assert b.t == 3.25


@settings(max_examples=50, deadline=None)
@given(
    p=arrays(np.float64, (N_JOINTS, 3), elements=st.floats(-5, 5, allow_nan=False)),
    s=arrays(np.int8, (N_JOINTS,), elements=st.integers(0, 2)),
    bid=st.integers(0, 2**31 - 1),
    t=st.floats(-1e6, 1e6, allow_nan=False),
)
def test_round_trip_property(p, s, bid, t) -> None:
    f = decode_frame(encode_frame([Skeleton(t, p, s, bid)], t))
    np.testing.assert_allclose(f.bodies[0].positions, p, atol=1e-6)
    np.testing.assert_array_equal(f.bodies[0].state, s)
    assert f.bodies[0].body_id == bid and f.t == t


def test_joint_names_are_case_and_underscore_free() -> None:
    m = msg(
        bodies=[
            {
                "id": 2,
                "joints": {
                    "HipCenter": [0, 0, 2],
                    "shoulder_left": [-0.2, 0.4, 2],
                    "SHOULDER_RIGHT": [0.2, 0.4, 2],
                },
                "state": {"HipCenter": 1},
            }
        ]
    )
    b = decode_frame(enc(m)).bodies[0]
    assert b.state[Joint.HIP_CENTER] == INFERRED and b.state[Joint.SHOULDER_LEFT] == TRACKED
    assert b.state[Joint.HEAD] == NOT_TRACKED  # absent joints are not tracked
    np.testing.assert_allclose(b.positions[Joint.SHOULDER_LEFT], [-0.2, 0.4, 2])


def test_positions_without_state_are_tracked_and_empty_frames_are_valid() -> None:
    m = msg(bodies=[{"id": 1, "positions": [[0, 0, 2]] * N_JOINTS}])
    assert np.all(decode_frame(enc(m)).bodies[0].state == TRACKED)
    assert decode_frame(enc(msg(bodies=[]))).bodies == ()


def _bad(code: str, data: bytes, **kw) -> SchemaError:
    with pytest.raises(SchemaError) as ei:
        decode_frame(data, **kw)
    assert ei.value.code == code, ei.value
    return ei.value


def test_rejections_name_the_fault() -> None:
    P20 = [[0, 0, 2]] * N_JOINTS
    _bad("not_json", b"{nope")
    _bad("not_json", b"\xff\xfe")
    _bad("type", b"[1, 2]")
    _bad("schema", enc(msg(schema="other")))
    _bad("version", enc(msg(version=2)))
    _bad("version", enc(msg(version="1")))
    _bad("type", enc(msg(t="now")))
    _bad("type", enc(msg(t=True)))
    _bad("type", enc(msg(frame=1.5)))
    _bad("type", enc(msg(bodies={"id": 1})))
    _bad("type", enc(msg(bodies=[{"positions": P20}])))  # no id
    _bad("type", enc(msg(bodies=[{"id": -1, "positions": P20}])))
    _bad("shape", enc(msg(bodies=[{"id": 1, "positions": P20[:19]}])))
    _bad("shape", enc(msg(bodies=[{"id": 1, "positions": [[0, 0]] * N_JOINTS}])))
    _bad("shape", enc(msg(bodies=[{"id": 1, "positions": P20, "state": [2] * 19}])))
    _bad("shape", enc(msg(bodies=[{"id": 1, "positions": P20, "joints": {}}])))
    _bad("shape", enc(msg(bodies=[{"id": 1, "positions": [[True, 0, 2]] * N_JOINTS}])))
    _bad("state", enc(msg(bodies=[{"id": 1, "positions": P20, "state": [3] * N_JOINTS}])))
    _bad("state", enc(msg(bodies=[{"id": 1, "joints": {"HEAD": [0, 1, 2]}, "state": {"HIP_CENTER": 2}}])))
    _bad("unknown_joint", enc(msg(bodies=[{"id": 1, "joints": {"TAIL": [0, 0, 2]}}])))
    _bad("duplicate_id", enc(msg(bodies=[{"id": 1, "positions": P20}, {"id": 1, "positions": P20}])))
    _bad("range", enc(msg(bodies=[{"id": 1, "positions": [[0, 0, 1e9]] * N_JOINTS}])))
    _bad("too_large", enc(msg(bodies=[{"id": i, "positions": P20} for i in range(17)])))
    e = _bad("too_large", b"x" * 2000, max_bytes=1000)
    assert "2000" in str(e)


def test_nan_and_infinity_are_rejected() -> None:
    text = json.dumps(msg()).replace("0.1", "NaN", 1)
    _bad("not_finite", text.encode())
    _bad("not_finite", json.dumps(msg()).replace("12.5", "Infinity").encode())


def test_address_parsing() -> None:
    assert parse_udp_address("5005") == ("127.0.0.1", 5005)
    assert parse_udp_address(":5005") == ("127.0.0.1", 5005)
    assert parse_udp_address("0.0.0.0:5005") == ("0.0.0.0", 5005)
    assert parse_udp_address("[::1]:5005") == ("::1", 5005)
    with pytest.raises(ConfigError, match="port"):
        parse_udp_address("host:port")
    with pytest.raises(ConfigError, match="IPv6"):
        parse_udp_address("[::1]5005")


# ------------------------------------------------------------------------------------------------------------
# Real datagrams.


def _wait_for(pred, timeout_s: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.002)
    return pred()


def test_udp_source_receives_frames_and_survives_bad_datagrams() -> None:
    src = parse_source("udp:127.0.0.1:0")
    assert isinstance(src, UdpSource)
    host, port = src.address
    assert host == "127.0.0.1" and port > 0
    src.start()
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        tx.sendto(encode_frame([body(1), body(2, x=1.2)], 5.0, frame=1), (host, port))
        assert _wait_for(lambda: src.latest() is not None)
        f = src.get()
        assert f is not None and sorted(b.body_id for b in f.bodies) == [1, 2]
        assert f.bodies[0].t == 5.0 and f.t_arrival > 0
        # Garbage of every kind: each counted, none fatal.
        for junk in (
            b"hello",
            enc(msg(version=9)),
            enc(msg(t=float("nan"))),
            enc(msg(bodies=[{"id": 1, "positions": [[0, 0, 2]] * 3}])),
            b"{" * 5000,
        ):
            tx.sendto(junk, (host, port))
        tx.sendto(encode_frame([body(3)], 6.0, by_name=True), (host, port))
        assert _wait_for(lambda: src.stats()["frames"] >= 2)
        f = src.get()
        assert f is not None and [b.body_id for b in f.bodies] == [3]
        assert _wait_for(lambda: sum(src.errors.values()) >= 5)
        errs = src.stats()["errors"]
        assert errs["not_json"] >= 1 and errs["too_large"] == 1 and errs["version"] == 1
        assert errs["shape"] == 1 and errs["not_finite"] == 1
        assert not src.done and src.error is None
    finally:
        tx.close()
        src.close()
    assert src.done


def test_udp_source_rejects_oversize_datagrams() -> None:
    src = UdpSource("127.0.0.1", 0, max_bytes=1024)
    src.start()
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        big = encode_frame([body(i) for i in range(3)], 1.0)
        assert len(big) > 1024
        tx.sendto(big, src.address)
        tx.sendto(encode_frame([body(1)], 2.0), src.address)
        assert _wait_for(lambda: src.latest() is not None and src.errors["too_large"] == 1)
        assert [b.body_id for b in src.latest().bodies] == [1]  # type: ignore[union-attr]
    finally:
        tx.close()
        src.close()


def test_udp_source_keeps_only_the_newest_frames_when_not_read() -> None:
    src = UdpSource("127.0.0.1", 0, queue_frames=4)
    src.start()
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for i in range(20):
            tx.sendto(encode_frame([body(1)], float(i)), src.address)
        assert _wait_for(lambda: src.stats()["frames"] == 20)
        got = []
        while (f := src.get()) is not None:
            got.append(f.bodies[0].t)
        assert got == [16.0, 17.0, 18.0, 19.0] and src.stats()["dropped"] == 16
    finally:
        tx.close()
        src.close()


def test_a_port_in_use_is_a_config_error() -> None:
    a = UdpSource("127.0.0.1", 0)
    try:
        with pytest.raises(ConfigError, match="cannot listen"):
            UdpSource("127.0.0.1", a.address[1])
    finally:
        a.close()


# ------------------------------------------------------------------------------------------------------------
# Hostile input: what a datagram can cost, and a flood beside good frames.


def _hostile() -> dict[str, bytes]:
    """Datagrams a hostile or broken sender might send, each under the 64 KB limit."""
    P20 = [[0.1, 0.2, 2.0]] * N_JOINTS
    many = enc(msg(bodies=[{"id": i, "positions": P20[:1]} for i in range(900)]))[:60000]
    return {
        "hundreds of bodies": enc(msg(bodies=[{"id": i, "joints": {"HEAD": [0, 1, 2]}} for i in range(400)])),
        "hundreds of bodies, cut": many,
        "deep lists": b"[" * 60000,
        "deep objects": b'{"a":' * 12000,
        "many lists": b"[[1]," * 12000 + b"[]]",
        "nested six deep": b'{"bodies":[{"positions":[[[0]]]}]}',
        "binary": bytes(range(256)) * 230,
    }


def test_hostile_datagrams_are_rejected_before_they_are_parsed(monkeypatch: pytest.MonkeyPatch) -> None:
    import kinemimic.sources.network as net

    calls = []
    real = json.loads
    monkeypatch.setattr(net.json, "loads", lambda *a, **k: (calls.append(1), real(*a, **k))[1])
    for name, data in _hostile().items():
        if name == "binary":
            continue  # not UTF-8: rejected by the decoder before json.loads too
        with pytest.raises(SchemaError) as ei:
            decode_frame(data)
        assert ei.value.code in ("too_large", "too_deep"), (name, ei.value)
    assert calls == []  # none of them reached the JSON parser
    # the largest frames of the schema pass the prechecks: 16 bodies, by rows or by name, pretty-printed too
    bodies = [body(i, x=0.1 * i) for i in range(16)]
    for by_name in (False, True):
        data = encode_frame(bodies, 1.0, by_name=by_name)
        for d in (data, json.dumps(real(data), indent=2).encode()):
            assert len(decode_frame(d).bodies) == 16
    assert len(calls) == 4


class _StepLog:
    """A stand-in pipeline that records the skeletons it is stepped with (the runtime's logic around it is
    what is tested)."""

    def __init__(self) -> None:
        from types import SimpleNamespace

        self.robot = SimpleNamespace(standing_q=np.zeros(2), max_velocity_rad_s=np.full(2, 50.0))
        self.mode = "show"
        self.t: list[float] = []

    def step(self, s: Skeleton):
        from kinemimic.motion import JointCommand

        self.t.append(s.t)
        return JointCommand(s.t, np.zeros(2))

    def hold(self, t: float):
        from kinemimic.motion import JointCommand

        return JointCommand(t, np.zeros(2), held=True)

    def reset(self) -> None:
        pass


def _flood_run(seconds: float) -> dict:
    """A 50 Hz runtime on a UDP source for ``seconds`` s while good frames arrive at 30 Hz, each with three
    hostile datagrams beside it (two of them 60 KB), plus a burst of 20 large ones every 0.2 s."""
    import threading

    from kinemimic.runtime import ListSink, MonotonicClock, OperatorSettings, Runtime, RuntimeSettings

    clock = MonotonicClock()
    src = UdpSource("127.0.0.1", 0, clock=clock)
    pipe = _StepLog()
    rt = Runtime(pipe, src, [ListSink(clock)], clock, RuntimeSettings(operator=OperatorSettings(policy="first")))
    hostile = list(_hostile().values())
    big = [hostile[0], hostile[2], hostile[6]]
    sent = {"good": 0, "bad": 0}
    stop = threading.Event()

    def sender() -> None:
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        t0 = time.perf_counter()
        k = 0
        while not stop.is_set() and time.perf_counter() - t0 < seconds - 0.6:
            tx.sendto(encode_frame([body(1)], 1.0 + k / 30.0, frame=k), src.address)
            sent["good"] += 1
            for j in range(3):
                tx.sendto(hostile[(3 * k + j) % len(hostile)], src.address)
                sent["bad"] += 1
            if k % 6 == 0:
                for j in range(20):
                    tx.sendto(big[j % 3], src.address)
                    sent["bad"] += 1
            k += 1
            time.sleep(max(0.0, t0 + k / 30.0 - time.perf_counter()))
        tx.close()

    th = threading.Thread(target=sender, daemon=True)
    th.start()
    try:
        rt.run(duration_s=seconds)
    finally:
        stop.set()
        th.join(2.0)
    st = rt.stats()
    return {
        "sent": sent,
        "missed": st["missed_ticks"],
        "ticks": st["ticks"],
        "operator_frames": st["operator_frames"],
        "dropped": st["source"]["dropped"],
        "errors": st["source"]["errors"],
        "stepped": pipe.t,
    }


@pytest.mark.slow
def test_a_flood_beside_good_frames_costs_no_tick_and_every_good_frame_is_followed() -> None:
    """The loop's own statistics say whether a tick was missed. A missed tick can also come from the machine
    (another process taking both cores for 20 ms); a flood that starved the loop would miss ticks in every
    run, so the test passes when one of three 3 s runs misses none; every run must follow every good frame."""
    runs = []
    for _ in range(3):
        r = _flood_run(3.0)
        runs.append(r)
        good, bad = r["sent"]["good"], r["sent"]["bad"]
        assert good >= 60 and bad >= 3 * good
        assert r["operator_frames"] == good, r  # every good frame reached the operator selection
        assert r["dropped"] == 0
        assert sum(r["errors"].values()) == bad, r  # every hostile datagram was counted, none taken as a frame
        assert r["errors"].get("over_budget", 0) == 0
        stepped = r["stepped"]
        assert stepped == sorted(stepped) and stepped[-1] == pytest.approx(1.0 + (good - 1) / 30.0)
        assert len(stepped) >= 0.9 * good  # hold mode steps once a tick on the newest frame
        if r["missed"] == 0:
            break
    else:
        pytest.fail(f"missed ticks in every run: {[r['missed'] for r in runs]}")
