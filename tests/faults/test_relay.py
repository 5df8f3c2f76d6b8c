"""The MAVLink fault relay on its own: datagrams through it on loopback, both ways."""

from __future__ import annotations

import itertools
import socket
import threading
import time

import pytest

from flightsw.errors import UsageError
from sitl.faults import LinkFaults, UdpRelay
from sitl.free_ports import free_udp_block


def _pair():
    base = free_udp_block(2)
    agent = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    agent.bind(("127.0.0.1", base + 1))
    autopilot = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    autopilot.bind(("127.0.0.1", 0))
    for s in (agent, autopilot):
        s.settimeout(0.5)
    return base, agent, autopilot


class _Receiver(threading.Thread):
    """Reads ``sock`` while the test sends, so the kernel's buffer never overflows."""

    def __init__(self, sock: socket.socket) -> None:
        super().__init__(daemon=True)
        self.sock, self.got, self.sender = sock, [], None

    def run(self) -> None:
        try:
            while True:
                data, self.sender = self.sock.recvfrom(100)
                self.got.append(int(data))
        except TimeoutError:
            return


def _receive_all(sock: socket.socket, send) -> tuple[list[int], tuple[str, int] | None]:
    receiver = _Receiver(sock)
    receiver.start()
    send()
    receiver.join(5.0)
    return receiver.got, receiver.sender


def test_the_relay_drops_duplicates_and_reorders_as_told_and_answers_back():
    base, agent, autopilot = _pair()
    relay = UdpRelay(base, base + 1, LinkFaults(drop=0.2, duplicate=0.1, reorder=0.1, seed=3))
    relay.start()
    try:

        def send_out():
            for k in range(1000):
                autopilot.sendto(str(k).encode(), ("127.0.0.1", base))
                time.sleep(0.0002)

        got, relay_addr = _receive_all(agent, send_out)
        c = relay.to_agent.counters
        assert len(got) == c.passed
        assert 150 < c.dropped < 250
        assert c.duplicated > 50 and len(got) - len(set(got)) == c.duplicated
        assert sum(b < a for a, b in itertools.pairwise(got)) >= 0.5 * c.reordered > 0
        # The agent answers whoever wrote to it, the relay, which hands it to the autopilot.
        assert relay_addr is not None

        def send_back():
            for k in range(500):
                agent.sendto(str(k).encode(), relay_addr)
                time.sleep(0.0002)

        back, _ = _receive_all(autopilot, send_back)
        assert len(back) == relay.to_autopilot.counters.passed
        assert 0.6 * 500 < len(back) < 1.0 * 500
    finally:
        relay.close()


def test_a_fault_spec_with_a_mistake_names_the_key_and_the_allowed_values():
    assert LinkFaults.parse("drop=0.2, jitter_s=0.05,seed=4") == LinkFaults(
        drop=0.2, jitter_s=0.05, seed=4
    )
    with pytest.raises(UsageError, match=r"loss=0\.2.*drop, duplicate, reorder"):
        LinkFaults.parse("loss=0.2")
    with pytest.raises(UsageError, match=r"drop=1\.5: allowed 0\.\.1"):
        LinkFaults.parse("drop=1.5")
    with pytest.raises(UsageError, match="jitter_s='x': not a number"):
        LinkFaults.parse("jitter_s=x")
