"""Faults on a Zenoh link between two vehicles' buses, through a TCP relay on loopback:
latency with jitter, a 2 s stall (the link is up but nothing moves), and a reset. A peer
lost to a stall or a reset is marked gone within its lease and a little more, and rejoins
once the link is healed."""

from __future__ import annotations

import statistics
import threading
import time

import pytest

from flightsw.core.messages import StateMsg
from flightsw.peer_bus import ZenohPeerBus
from flightsw.zenoh_config import LEASE_MS
from sitl.faults import StreamFaults, TcpRelay
from sitl.free_ports import free_tcp_block
from tests.integration.zenoh_support import open_session, poll  # noqa: F401

pytestmark = pytest.mark.slow

SWARM = "faults"
LEASE_S = LEASE_MS / 1000.0


@pytest.fixture
def relayed(open_session):  # noqa: F811
    """``relayed(faults)``: vehicle 1 listening, vehicle 2 reaching it only through a relay
    with ``faults``; both buses see each other when it returns."""
    made: list[tuple[ZenohPeerBus, ZenohPeerBus, TcpRelay]] = []

    def make(faults: StreamFaults | None = None):
        base = free_tcp_block(4)
        relay = TcpRelay(base + 3, base + 1, faults or StreamFaults())
        relay.start()
        s1 = open_session(1, base, [1])  # listens on base + 1, dials nobody
        s2 = open_session(None, base + 2, [1])  # listens nowhere, dials base + 3: the relay
        b1, b2 = ZenohPeerBus(s1, SWARM, 1, 2), ZenohPeerBus(s2, SWARM, 2, 2)
        made.append((b1, b2, relay))
        poll(lambda: b1.alive_peers() == {2} and b2.alive_peers() == {1}, 10.0, "both alive")
        return b1, b2, relay

    yield make
    for b1, b2, relay in made:
        b1.close()
        b2.close()
        relay.close()


def _state(t_s: float) -> StateMsg:
    return StateMsg(sender_id=2, t_s=t_s, pos_ned_m=(0.0, 0.0, -10.0),
                    vel_ned_m_s=(0.0, 2.0, 0.0), phase="cruise", slot=1, ready=True)  # fmt: skip


def test_latency_of_100_plus_minus_50_ms_delays_states_in_order_and_loses_none(relayed):
    b1, b2, _ = relayed(StreamFaults(latency_s=0.05, jitter_s=0.1, seed=1))
    b1.drain()
    sent = 50

    def publish() -> None:
        for _ in range(sent):  # 10 Hz for 5 s
            b2.publish(_state(time.time()))
            time.sleep(0.1)

    publisher = threading.Thread(target=publish)
    publisher.start()
    ages: list[float] = []
    end = time.monotonic() + 6.0
    while len(ages) < sent and time.monotonic() < end:
        ages += [time.time() - m.t_s for m in b1.drain().messages]
        time.sleep(0.005)  # the receiver's polling period
    publisher.join()
    assert len(ages) == sent  # TCP: late, never lost
    # 50 ms + up to 100 ms, in order: a chunk waits for any later-drawn one ahead of it.
    assert 0.07 <= statistics.median(ages) <= 0.16
    assert max(ages) <= 0.3
    assert b1.alive_peers() == {2}  # latency within the lease keeps the peer


def test_a_2_s_stall_marks_the_peer_gone_within_its_lease_and_it_rejoins(relayed):
    b1, _, relay = relayed()
    t0 = time.monotonic()
    relay.stall(2.0)
    poll(lambda: 2 not in b1.alive_peers(), LEASE_S + 1.5, "vehicle 2 marked gone")
    lost_s = time.monotonic() - t0
    poll(lambda: b1.alive_peers() == {2}, 10.0, "vehicle 2 back")
    back_s = time.monotonic() - t0
    assert LEASE_S * 0.5 <= lost_s <= LEASE_S + 1.5
    assert back_s >= 2.0  # not before the link moves again


def test_a_reset_link_is_noticed_at_once_and_redialled(relayed):
    b1, b2, relay = relayed()
    b1.drain()
    t0 = time.monotonic()
    relay.reset()
    events: list[tuple[str, float]] = []  # the bus's own record: a redial can be that quick

    def left_and_back() -> bool:
        inbox = b1.drain()
        now = time.monotonic() - t0
        events.extend([("left", now) for p in inbox.left if p == 2])
        events.extend([("joined", now) for p in inbox.joined if p == 2])
        kinds = [k for k, _ in events]
        return "left" in kinds and kinds[-1] == "joined" and b2.alive_peers() == {1}

    poll(left_and_back, 10.0, "vehicle 2 gone and back")
    lost_s = next(t for k, t in events if k == "left")
    back_s = events[-1][1]
    assert relay.connections >= 2  # vehicle 2 dialled again
    assert lost_s <= LEASE_S + 1.5 and back_s <= 5.0


def test_a_partition_of_2_and_1_for_10_s_is_seen_by_both_sides_and_heals(open_session):  # noqa: F811
    """Vehicles 1 and 2 linked directly; vehicle 3 reaches each through its own relay. The
    partition holds both of vehicle 3's links for 10 s."""
    base = free_tcp_block(6)
    to_1 = TcpRelay(base + 4, base + 1, StreamFaults())
    to_2 = TcpRelay(base + 5, base + 2, StreamFaults())
    for relay in (to_1, to_2):
        relay.start()
    s1 = open_session(1, base, [1])
    s2 = open_session(2, base, [1, 2])  # listens on base + 2, dials vehicle 1 directly
    s3 = open_session(None, base + 3, [1, 2])  # dials base + 4 and base + 5: the relays
    buses = {vid: ZenohPeerBus(s, SWARM, vid, 3) for vid, s in ((1, s1), (2, s2), (3, s3))}
    try:
        everyone = {1: {2, 3}, 2: {1, 3}, 3: {1, 2}}
        poll(lambda: all(buses[v].alive_peers() == everyone[v] for v in buses), 10.0, "all")
        t0 = time.monotonic()
        for relay in (to_1, to_2):
            relay.stall(10.0)
        apart = {1: {2}, 2: {1}, 3: set()}
        poll(lambda: all(buses[v].alive_peers() == apart[v] for v in buses), LEASE_S + 1.5,
             "the partition seen from both sides")  # fmt: skip
        split_s = time.monotonic() - t0
        while time.monotonic() - t0 < 9.5:  # the two keep each other all along
            assert buses[1].alive_peers() == {2} and buses[2].alive_peers() == {1}
            time.sleep(0.1)
        poll(lambda: all(buses[v].alive_peers() == everyone[v] for v in buses), 10.0, "healed")
        healed_s = time.monotonic() - t0 - 10.0
        assert split_s <= LEASE_S + 1.5
        assert 0.0 <= healed_s <= 5.0
    finally:
        for bus in buses.values():
            bus.close()
        for relay in (to_1, to_2):
            relay.close()
