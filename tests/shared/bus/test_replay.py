"""Replay: what is selected (keys, start, never steering), payload rewriting (restamp, robot id) and the
schedule (original spacing ÷ rate), with a recording ``put`` instead of a bus."""

from __future__ import annotations

import time

import msgpack
import pytest

from shared.bus import messages as M
from shared.bus.keys import Keys
from shared.bus.mcap_io import Channel, RecordedMessage
from shared.bus.replay import Replayer, ReplayError, rewrite, select, topic_matches

K = Keys("walker1")


def msg(key: str, t_s: float, payload: bytes | None = None) -> RecordedMessage:
    ch = Channel(1, key, "msgpack", "", "", b"", {})
    data = payload if payload is not None else M.encode(M.SimEvent(kind="start", stamp_s=t_s))
    return RecordedMessage(ch, int(t_s * 1e9), int(t_s * 1e9), 1, data)


def test_key_patterns():
    assert topic_matches("odometry", ["odometry"]) and not topic_matches("odometry/x", ["odometry"])
    assert topic_matches("heartbeat/controller", ["heartbeat/*"]) and topic_matches("motor/state", ["**"])
    assert topic_matches("pose/initial", ["pose/**"]) and not topic_matches("pose/initial", ["pose"])


def test_select_keys_start_and_what_is_never_replayed():
    msgs = [msg(K.odometry, 10.0), msg(K.steering, 10.1), msg(K.heartbeat("controller"), 10.2), msg(K.wheels, 10.5),
            msg(K.odometry, 12.0), msg(K.status("api"), 12.1)]  # fmt: skip
    everything = select(msgs)
    assert [m.key for m in everything.messages] == [K.odometry, K.wheels, K.odometry]  # no steering, no heartbeats
    assert everything.skipped == {"steering (never replayed)": 1, "heartbeat/controller (only when named)": 1,
                                  "status/api (only when named)": 1}  # fmt: skip
    named = select(msgs, ["odometry", "heartbeat/*"], start_s=0.15)
    assert [m.key for m in named.messages] == [K.heartbeat("controller"), K.odometry]
    assert [m.key for m in select(msgs, [K.wheels]).messages] == [K.wheels]  # a full key works too
    with pytest.raises(ReplayError, match="steer"):
        select(msgs, ["odometry", "steering"])


def test_rewrite_restamps_every_stamp_and_the_robot():
    pose = M.Pose(seq=3, x_m=1.0, y_m=2.0, theta_rad=0.0, stamp_s=100.0, odom_stamp_s=99.5)
    data = M.encode(pose)
    assert rewrite(data, shift_s=None, robot=None) is data  # unchanged bytes unless asked
    out = M.decode(rewrite(data, shift_s=1000.0, robot="walker7"), M.Pose)
    assert (out.stamp_s, out.odom_stamp_s, out.robot_id) == (1100.0, 1099.5, "walker7")
    assert out.model_dump(exclude={"stamp_s", "odom_stamp_s", "robot_id"}) == pose.model_dump(
        exclude={"stamp_s", "odom_stamp_s", "robot_id"})
    none = M.encode(M.Pose(seq=3, x_m=1.0, y_m=2.0, theta_rad=0.0, stamp_s=100.0))  # odom_stamp_s 0 = none: kept 0
    assert M.decode(rewrite(none, shift_s=5.0, robot=None), M.Pose).odom_stamp_s == 0.0
    assert rewrite(b"\xc1junk", shift_s=5.0, robot="x") == b"\xc1junk"


def test_schedule_keeps_the_spacing_divided_by_the_rate_and_restamps_to_now():
    msgs = [msg(K.odometry, 1000.0 + 0.02 * i) for i in range(20)]
    got: list[tuple[float, str, bytes]] = []
    rep = Replayer(msgs, rate=2.0, put=lambda k, d: got.append((time.perf_counter(), k, d)), robot="walker2")
    t_wall = time.time()
    st = rep.run()
    assert st.sent == 20 and len(got) == 20
    # never early: message i leaves at or after its slot t0 + i · 20 ms ÷ 2 (how late depends on the machine)
    assert len(st.late_ms) == 20 and all(late >= 0 for late in st.late_ms)
    for i, (t, _k, _d) in enumerate(got):
        assert t - got[0][0] >= i * 0.010 - st.late_ms[0] / 1e3 - 1e-6
    assert got[0][1] == "humanav/walker2/odometry"
    first = msgpack.unpackb(got[0][2])
    assert first["robot_id"] == "walker2" and abs(first["stamp_s"] - t_wall) < 1.0  # moved to the replay's time
    fast: list[bytes] = []
    assert Replayer(msgs, rate=0, put=lambda k, d: fast.append(d), restamp=False).run().sent == 20
    assert fast == [m.data for m in msgs]  # rate 0, no restamp: every byte as recorded


def test_bad_rate_is_refused():
    with pytest.raises(ReplayError, match="rate"):
        Replayer([], rate=-1, put=lambda k, d: None)


def test_loop_starts_again_until_stopped():
    import threading

    msgs = [msg(K.odometry, 1000.0 + 0.001 * i) for i in range(10)]
    stop = threading.Event()
    sent: list[bytes] = []

    def put(_k: str, d: bytes) -> None:
        sent.append(d)
        if len(sent) == 25:
            stop.set()

    st = Replayer(msgs, rate=0, loop=True, restamp=False, put=put).run(stop)
    assert st.sent == 25 and st.loops == 2 and sent[10:20] == sent[:10]  # the third loop was stopped midway
