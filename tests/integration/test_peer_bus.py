"""The Zenoh peer bus on loopback: real sessions, real sockets, free ports.

Two agents exchange their traffic; a hostile publisher's payloads are dropped and counted by
reason and never raise; a peer killed with SIGKILL (or frozen) is reported as left within the
lease; the ground station's commands and the agents' status go both ways.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
import zenoh

from flightsw.core.messages import DetectionMsg, PlanMsg, StateMsg
from flightsw.core.validate import check_message
from flightsw.keys import (
    command_key,
    detection_key,
    perception_key,
    plan_key,
    sensor_key,
    state_key,
)
from flightsw.peer_bus import GroundStation, ZenohPeerBus
from flightsw.wire import MAX_PAYLOAD_BYTES, AgentStatusMsg, CommandMsg, clock_skew_problem, encode
from flightsw.zenoh_config import Participants, session_config
from tests.conftest import ROOT
from tests.integration.conftest import free_tcp_block
from tests.integration.zenoh_support import open_session, poll  # noqa: F401

SWARM = "bus"


def _state(sender: int, t_s: float = 1.0, **kw) -> StateMsg:
    base = dict(
        sender_id=sender, t_s=t_s, pos_ned_m=(1.0, 2.0, -10.0), vel_ned_m_s=(0.5, 0.0, 0.0),
        phase="cruise", slot=sender - 1, ready=True,
    )  # fmt: skip
    return StateMsg(**{**base, **kw})


def _detection(sender: int, seq: int = 1) -> DetectionMsg:
    return DetectionMsg(
        sender_id=sender, seq=seq, t_s=2.0, observer_ne_m=(0.0, 1.0),
        observer_vel_ne_m_s=(0.0, 2.0), range_m=12.0, bearing_rad=0.3, left_edge_rad=0.2,
        right_edge_rad=0.4,
    )  # fmt: skip


def _plan(sender: int) -> PlanMsg:
    return PlanMsg(
        sender_id=sender, proposer_id=sender, epoch=1, score=3.5, t0_s=4.0, step_s=0.5,
        vehicle_ids=(1, 2), waypoints_ne_m=(((0.0, 0.0), (0.0, 1.0)), ((5.0, 0.0), (5.0, 1.0))),
        obstacle_ne_m=(0.0, 30.0), obstacle_vel_ne_m_s=(0.0, -1.0), obstacle_radius_m=3.0,
    )  # fmt: skip


def _drain_until(bus: ZenohPeerBus, done, timeout_s: float = 5.0):
    """Drain ``bus`` repeatedly, accumulating, until ``done(inboxes)``."""
    got = []

    def probe():
        got.append(bus.drain())
        return done(got)

    poll(probe, timeout_s, "messages")
    return got


def _flat(inboxes, field: str) -> list:
    return [x for box in inboxes for x in getattr(box, field)]


@pytest.fixture
def two_agents(open_session):  # noqa: F811
    """Buses of vehicles 1 and 2 of a 2-vehicle swarm, and a raw session (the ground
    station's participant number)."""
    base = free_tcp_block(len(Participants(2).all) + 1)
    everyone = Participants(2).all
    s1 = open_session(1, base, everyone)
    s2 = open_session(2, base, everyone)
    raw = open_session(Participants(2).ground_station, base, everyone)
    b1 = ZenohPeerBus(s1, SWARM, 1, 2)
    b2 = ZenohPeerBus(s2, SWARM, 2, 2)
    poll(lambda: b1.alive_peers() == {2} and b2.alive_peers() == {1}, 5.0, "both alive")
    # The raw session's puts reach only the subscribers it knows of: the agents' tokens,
    # declared after their subscribers, tell it knows them all.
    presence = GroundStation(raw, SWARM)
    assert presence.wait_for_agents([1, 2], timeout_s=5.0)
    yield b1, b2, raw
    presence.close()
    b1.close()
    b2.close()


def test_two_buses_exchange_state_detection_and_plan(two_agents):
    b1, b2, _ = two_agents
    for msg in [_state(1), _detection(1), _plan(1)]:
        b1.publish(msg)
    b2.publish(_state(2))

    got2 = _drain_until(b2, lambda boxes: len(_flat(boxes, "messages")) >= 3)
    # Order is kept per key, not across keys.
    assert sorted(_flat(got2, "messages"), key=lambda m: type(m).__name__) == [
        _detection(1), _plan(1), _state(1)
    ]  # fmt: skip
    got1 = _drain_until(b1, lambda boxes: len(_flat(boxes, "messages")) >= 1)
    assert _flat(got1, "messages") == [_state(2)]  # not its own messages
    assert 1 in _flat(got2, "joined") or 1 in b2.alive_peers()
    assert b1.dropped == {} and b2.dropped == {}
    with pytest.raises(ValueError, match="cannot send as 2"):
        b1.publish(_state(2))


def test_hostile_payloads_are_dropped_counted_and_never_raise(two_agents):
    b1, _, raw = two_agents
    rng = np.random.default_rng(7)
    state_msg = encode(_state(2))
    nan_state = encode(_state(2, pos_ned_m=(math.nan, 0.0, 0.0)))  # NaN travels as null
    hostile = [
        (state_key(SWARM, 2), rng.bytes(300), "malformed"),
        (state_key(SWARM, 2), b"x" * (MAX_PAYLOAD_BYTES + 1), "oversized"),
        (state_key(SWARM, 2), b"hello, not json", "malformed"),
        (state_key(SWARM, 2), b'{"type": "state", "v": 1}', "malformed"),
        (state_key(SWARM, 2), encode(CommandMsg(seq=1, command="land")), "malformed"),
        (state_key(SWARM, 2), b"[" * 10_000 + b"]" * 10_000, "malformed"),
        (state_key(SWARM, 2), nan_state, "malformed"),
        (state_key(SWARM, 2), state_msg.replace(b'"t_s":1.0', b'"t_s":1e999'), "malformed"),
        (detection_key(SWARM, 2), state_msg, "wrong_key"),
        (plan_key(SWARM, 2), encode(_detection(2)), "wrong_key"),
        (f"flightsw/{SWARM}/state/two", state_msg, "wrong_key"),
        (state_key(SWARM, 2), encode(_state(3)), "key_sender_mismatch"),
        (state_key(SWARM, 1), encode(_state(1)), "own_echo"),
        (sensor_key(SWARM, 1), encode(_detection(2)), "key_sender_mismatch"),
        (sensor_key(SWARM, 1), encode(_state(1)), "wrong_key"),
        (perception_key(SWARM, 1), encode(_detection(3)), "key_sender_mismatch"),
        (perception_key(SWARM, 1), b"{not json", "malformed"),
        (command_key(SWARM), b'{"type": "command", "seq": "x"}', "malformed"),
        (command_key(SWARM), b"\xff" * (MAX_PAYLOAD_BYTES + 10), "oversized"),
    ]
    # What the transport lets through: well-formed messages on the right key. Their content
    # is the decision code's to judge.
    passing = [
        (state_key(SWARM, 2), encode(_state(2, pos_ned_m=(1e7, 0.0, 0.0))), "out_of_range"),
        (state_key(SWARM, 9), encode(_state(9)), "unknown_sender"),
        (detection_key(SWARM, 2), encode(_detection(2, seq=5)), None),
        (state_key(SWARM, 2), state_msg, None),
    ]
    own = encode(_detection(1, seq=9))
    perceived = encode(_detection(1, seq=10))  # from an onboard perception node
    now = time.time()
    commands = [
        encode(CommandMsg(seq=10, command="hold", target_id=2, sent_unix_s=now)),  # not ours
        encode(CommandMsg(seq=11, command="land", target_id=1, sent_unix_s=now)),
        encode(CommandMsg(seq=11, command="land", target_id=1, sent_unix_s=now)),  # a repeat
        encode(CommandMsg(seq=12, command="return", sent_unix_s=now)),
    ]
    # Blocking puts: under load Zenoh's default (drop when its queue is full) could lose
    # some of this burst in the transport, which is not what the test is about.
    block = zenoh.CongestionControl.BLOCK
    for key, payload, _ in [*hostile, *passing]:
        raw.put(key, payload, congestion_control=block)
    raw.put(sensor_key(SWARM, 1), own, congestion_control=block)
    raw.put(perception_key(SWARM, 1), perceived, congestion_control=block)
    for payload in commands:
        raw.put(command_key(SWARM), payload, congestion_control=block)

    got = _drain_until(
        b1,
        lambda boxes: (
            len(_flat(boxes, "messages")) >= len(passing)
            and len(_flat(boxes, "commands")) >= 2
            and len(_flat(boxes, "own_detections")) >= 2
            and sum(b1.dropped.values()) >= len(hostile) + 1
        ),
    )
    expected: dict[str, int] = {}
    for _, _, reason in hostile:
        expected[reason] = expected.get(reason, 0) + 1
    expected["command_replayed"] = 1
    assert b1.dropped == expected
    # Each key keeps its order; across keys arrival order is the transport's.
    messages = _flat(got, "messages")
    assert sorted((encode(m), check_message(m, 2, 1) or "") for m in messages) == sorted(
        (payload, reason or "") for _, payload, reason in passing
    )
    assert sorted(d.seq for d in _flat(got, "own_detections")) == [9, 10]
    assert [(c.seq, c.command) for c in _flat(got, "commands")] == [(11, "land"), (12, "return")]
    # Still working after all that.
    raw.put(state_key(SWARM, 2), encode(_state(2, t_s=9.0)))
    later = _drain_until(b1, lambda boxes: _flat(boxes, "messages"))
    assert _flat(later, "messages") == [_state(2, t_s=9.0)]


def test_a_peer_that_starts_later_and_only_listens_is_reached(open_session):  # noqa: F811
    """Vehicle 1 dials nobody (no lower number): vehicle 2's connect retries must reach it
    when it starts later."""
    base = free_tcp_block(len(Participants(2).all) + 1)
    bus = ZenohPeerBus(open_session(2, base, Participants(2).all), SWARM, 2, 2)
    time.sleep(1.5)  # its first connection attempts fail: nobody listens yet
    late = ZenohPeerBus(open_session(1, base, Participants(2).all), SWARM, 1, 2)
    try:
        _drain_until(bus, lambda boxes: 1 in _flat(boxes, "joined"), timeout_s=3.0)
    finally:
        late.close()
        bus.close()


_PEER_SCRIPT = textwrap.dedent(
    """
    import sys, time, zenoh
    from flightsw.peer_bus import ZenohPeerBus
    from flightsw.zenoh_config import Participants, session_config
    base = int(sys.argv[1])
    session = zenoh.open(session_config(2, base, Participants(2).all))
    bus = ZenohPeerBus(session, sys.argv[2], 2, 2)
    print("ready", flush=True)
    time.sleep(60)
    """
)


@pytest.mark.parametrize("how", ["SIGKILL", "SIGSTOP"])
def test_a_lost_peer_is_reported_left_within_the_lease(open_session, how):  # noqa: F811
    base = free_tcp_block(len(Participants(2).all) + 1)
    bus = ZenohPeerBus(open_session(1, base, Participants(2).all), SWARM, 1, 2)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    peer = subprocess.Popen(
        [sys.executable, "-c", _PEER_SCRIPT, str(base), SWARM],
        stdout=subprocess.PIPE,
        env=env,
        cwd=ROOT,
    )
    try:
        assert peer.stdout.readline().strip() == b"ready"
        joined = _drain_until(bus, lambda boxes: 2 in _flat(boxes, "joined"), timeout_s=10.0)
        assert not _flat(joined, "left")
        t_lost = time.monotonic()
        peer.send_signal(getattr(signal, how))
        _drain_until(bus, lambda boxes: 2 in _flat(boxes, "left"), timeout_s=3.0)
        noticed_s = time.monotonic() - t_lost
        print(f"{how}: peer loss noticed after {noticed_s * 1000:.0f} ms")
        assert noticed_s < 1.5
        assert bus.alive_peers() == frozenset()
    finally:
        peer.kill()
        peer.wait(5)
        bus.close()


def test_ground_station_commands_status_and_presence(open_session):  # noqa: F811
    base = free_tcp_block(len(Participants(3).all) + 1)
    everyone = Participants(3).all
    clock = [1_000.0]
    session = open_session(Participants(3).ground_station, base, everyone)
    ground = GroundStation(session, SWARM, clock=lambda: clock[0])
    buses = [
        ZenohPeerBus(open_session(i, base, everyone), SWARM, i, 3, clock=lambda: clock[0])
        for i in (1, 2, 3)
    ]
    try:
        assert ground.wait_for_agents([1, 2, 3], timeout_s=5.0)
        start = ground.send("start")
        assert start.epoch_unix_s == 1_000.0 and start.target_id == 0
        land = ground.send("land", target_id=2)
        assert land.seq > start.seq
        for bus in buses:
            got = _drain_until(bus, lambda boxes: _flat(boxes, "commands"))
            time.sleep(0.1)  # let a wrongly delivered second command show up
            cmds = _flat([*got, bus.drain()], "commands")
            want = ["start", "land"] if bus.vehicle_id == 2 else ["start"]
            assert [c.command for c in cmds] == want

        for bus in buses:
            bus.publish_status(
                AgentStatusMsg(sender_id=bus.vehicle_id, t_unix_s=5.0, stage="mission")
            )
        poll(lambda: len(ground.statuses()) == 3, 5.0, "three status reports")
        assert {k: s.stage for k, s in ground.statuses().items()} == {
            1: "mission",
            2: "mission",
            3: "mission",
        }
        buses[2].close()
        poll(lambda: ground.alive() == {1, 2}, 3.0, "vehicle 3 gone")
    finally:
        ground.close()
        for bus in buses:
            bus.close()


def test_replayed_out_of_order_stale_and_absurd_commands_are_refused_and_counted(two_agents):
    """A command is good once and for its window. Of the ground station's 1000 commands all
    arrive; of 1000 replays of a recorded one, none; one out of order, one stale, one from a
    clock far ahead (1e308), one without a send time: none, each refusal counted."""
    b1, _, raw = two_agents
    block = zenoh.CongestionControl.BLOCK
    now = time.time()

    def put(**fields):
        raw.put(command_key(SWARM), encode(CommandMsg(**fields)), congestion_control=block)

    for seq in range(1, 1001):
        put(seq=seq, command="hold", sent_unix_s=now)
    for _ in range(1000):
        put(seq=500, command="land", sent_unix_s=now)  # recorded and replayed
    put(seq=999, command="land", sent_unix_s=now)  # out of order
    put(seq=2000, command="land", sent_unix_s=now - 60.0)  # stale
    put(seq=2001, command="land", sent_unix_s=1e308)  # absurd
    put(seq=2002, command="land")  # unstamped
    put(seq=2003, command="land", sent_unix_s=now, valid_for_s=3600.0)  # a window too long
    put(seq=2004, command="return", sent_unix_s=now)  # still taken after all that

    want = {"command_replayed": 1001, "command_stale": 1, "command_from_the_future": 1,
            "command_unstamped": 1, "command_bad_window": 1}  # fmt: skip
    got = _drain_until(b1, lambda boxes: len(_flat(boxes, "commands")) >= 1001, timeout_s=20.0)
    poll(lambda: b1.dropped == want, 10.0, f"refusals counted ({b1.dropped})")
    taken = [c for c in _flat([*got, b1.drain()], "commands")]
    assert [c.seq for c in taken] == [*range(1, 1001), 2004]
    assert all(c.command == "hold" for c in taken[:1000]) and taken[-1].command == "return"


def test_the_loopback_file_is_what_the_default_builds():
    """configs/zenoh/peer_loopback.json5 documents the default: participant 3 of three."""
    from_file = zenoh.Config.from_file(str(ROOT / "configs" / "zenoh" / "peer_loopback.json5"))
    built = session_config(3, 7447, Participants(3).all)
    keys = ("mode", "listen", "connect", "scouting", "transport/link/tx", "transport/shared_memory")
    for key in keys:
        assert json.loads(from_file.get_json(key)) == json.loads(built.get_json(key)), key


@pytest.mark.parametrize("name", ["peer_loopback", "router", "multi_machine_peer"])
def test_shared_memory_is_off_in_every_shipped_config(name):
    """Zenoh's lazily set-up shared-memory pool stalled every control loop at the first large
    message (an 8-vehicle plan); the default and every shipped file turn it off."""
    from_file = zenoh.Config.from_file(str(ROOT / "configs" / "zenoh" / f"{name}.json5"))
    assert json.loads(from_file.get_json("transport/shared_memory/enabled")) is False
    built = session_config(1, 7447, Participants(3).all)
    assert json.loads(built.get_json("transport/shared_memory/enabled")) is False


def test_each_bus_measures_how_far_its_clock_is_from_its_peers(open_session):  # noqa: F811
    base = free_tcp_block(len(Participants(3).all) + 1)
    everyone = Participants(3).all
    skew_s = {1: 0.0, 2: 0.0, 3: 5.0}  # vehicle 3's clock runs 5 s ahead

    def clock_of(i: int):
        return lambda: time.time() + skew_s[i]

    buses = {
        i: ZenohPeerBus(open_session(i, base, everyone), SWARM, i, 3, clock=clock_of(i))
        for i in (1, 2, 3)
    }
    try:
        poll(lambda: all(len(b.alive_peers()) == 2 for b in buses.values()), 5.0, "all alive")
        for _ in range(3):
            for i, bus in buses.items():
                stamp = time.time() + skew_s[i]
                bus.publish_status(AgentStatusMsg(sender_id=i, t_unix_s=stamp, stage="airborne"))
            time.sleep(0.05)
        poll(lambda: all(len(b.peer_clock_offsets()) == 2 for b in buses.values()), 5.0,
             "every peer's clock heard")  # fmt: skip
        offsets = {i: b.peer_clock_offsets() for i, b in buses.items()}
        assert offsets[3][1] == pytest.approx(5.0, abs=0.2)
        assert offsets[1][3] == pytest.approx(-5.0, abs=0.2)
        assert offsets[1][2] == pytest.approx(0.0, abs=0.2)
        # Only vehicle 3 is off from most of its peers.
        assert [i for i, o in offsets.items() if clock_skew_problem(o)] == [3]
        # A status on another vehicle's key does not count as that vehicle's clock.
        buses[1]._status_pub.put(
            encode(AgentStatusMsg(sender_id=2, t_unix_s=0.0, stage="airborne"))
        )
        poll(lambda: buses[3].dropped.get("key_sender_mismatch", 0) >= 1, 5.0, "mismatch")
        assert buses[3].peer_clock_offsets()[2] == pytest.approx(5.0, abs=0.2)
    finally:
        for bus in buses.values():
            bus.close()
