"""The authenticated bus on loopback: real Zenoh sessions over mutual TLS with the access
control of ``flightsw certs``. Outsiders open no session; a vehicle can put only its own
keys; only the ground station commands."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest
import zenoh

from flightsw.certs_command import write_swarm
from flightsw.core.messages import StateMsg
from flightsw.keys import command_key, state_key
from flightsw.peer_bus import GroundStation, ZenohPeerBus
from flightsw.secure_bus import ground_name, vehicle_name
from flightsw.wire import CommandMsg, encode
from tests.integration.conftest import free_tcp_block
from tests.integration.zenoh_support import poll

SWARM = "secure"
VEHICLES = 2


def _state(sender: int, t_s: float = 1.0) -> StateMsg:
    return StateMsg(
        sender_id=sender, t_s=t_s, pos_ned_m=(1.0, 2.0, -10.0),
        vel_ned_m_s=(0.5, 0.0, 0.0), phase="cruise", slot=sender - 1, ready=True,
    )  # fmt: skip


@pytest.fixture
def swarm_certs(tmp_path):
    base = free_tcp_block(VEHICLES + 4) - 1  # participant k listens on base + k
    write_swarm(tmp_path / "certs", SWARM, VEHICLES, base_port=base)
    return tmp_path / "certs", base


def _config(certs: Path, name: str) -> zenoh.Config:
    return zenoh.Config.from_file(str(certs / "zenoh" / f"{name}.json5"))


@pytest.fixture
def sessions():
    opened: list[zenoh.Session] = []

    def open_(conf: zenoh.Config) -> zenoh.Session:
        s = zenoh.open(conf)
        opened.append(s)
        return s

    yield open_
    for s in opened:
        s.close()


def _peers(session: zenoh.Session) -> list:
    return list(session.info.peers_zid())


def test_outsiders_open_no_session_and_only_the_ground_station_commands(
    swarm_certs, sessions, tmp_path
):
    certs, base = swarm_certs
    v1 = sessions(_config(certs, vehicle_name(SWARM, 1)))
    bus = ZenohPeerBus(v1, SWARM, 1, VEHICLES)
    v2 = sessions(_config(certs, vehicle_name(SWARM, 2)))
    gcs_session = sessions(_config(certs, ground_name(SWARM)))
    poll(lambda: len(_peers(v1)) == 2, 10.0, "vehicle 1 linked to vehicle 2 and the ground")

    # A plain-TCP participant and one whose certificate comes from another CA: no session.
    plain = zenoh.Config.from_json5(json.dumps({
        "mode": "peer", "connect": {"endpoints": [f"tcp/127.0.0.1:{base + 1}"]},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
    }))  # fmt: skip
    write_swarm(tmp_path / "other", SWARM, VEHICLES, base_port=base + 1000)
    forged = json.loads((tmp_path / "other" / "zenoh" / f"{ground_name(SWARM)}.json5").read_text())
    forged["listen"]["endpoints"] = []
    forged["connect"]["endpoints"] = [f"tls/127.0.0.1:{base + 1}"]
    outsiders = [sessions(plain), sessions(zenoh.Config.from_json5(json.dumps(forged)))]
    time.sleep(2.0)
    assert [len(_peers(s)) for s in outsiders] == [0, 0]
    assert len(_peers(v1)) == 2

    # Vehicle 2's certificate puts 1000 commands and vehicle 1's state: none arrives.
    now = time.time()
    for seq in range(1, 1001):
        v2.put(command_key(SWARM), encode(CommandMsg(seq=seq, command="land", sent_unix_s=now)))
    v2.put(state_key(SWARM, 1), encode(_state(1)))
    v2.put(state_key(SWARM, 2), encode(_state(2)))  # its own: arrives
    for s in outsiders:
        s.put(command_key(SWARM), encode(CommandMsg(seq=5000, command="land", sent_unix_s=now)))
    got = []
    poll(lambda: got.append(bus.drain()) or any(b.messages for b in got), 10.0, "own state")
    time.sleep(1.0)
    got.append(bus.drain())
    assert [c for b in got for c in b.commands] == []
    assert [m.sender_id for b in got for m in b.messages] == [2]

    # The ground station's 1000 commands: all of them.
    ground = GroundStation(gcs_session, SWARM)
    try:
        for _ in range(1000):
            ground.send("hold")
        taken: list = []
        poll(lambda: taken.extend(bus.drain().commands) or len(taken) >= 1000, 20.0, "1000")
        assert len(taken) == 1000 and all(c.command == "hold" for c in taken)
    finally:
        ground.close()
        bus.close()
