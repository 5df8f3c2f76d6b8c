"""Zenoh session configurations: the default for one machine, and user files for the rest.

The default needs no router and no multicast: every process of a run is a *participant* with a
fixed number, listens on ``tcp/127.0.0.1:<base_port + number>`` and connects to the endpoints
of those with lower numbers (:func:`dialled`), retrying in the background while they are not
up yet. Numbers, for a swarm of
``n`` vehicles (see :class:`Participants`):

==========================  ===========
agent of vehicle ``id``     ``id`` (1..n)
simulated world             n + 1
mock autopilot              n + 2
ground station / launcher   n + 3
==========================  ===========

A participant that dies is noticed by its peers within about a second: on loopback the
kernel closes a killed process's sockets at once (a few ms); a process that hangs, or a link
that goes quiet, is declared dead when its lease (:data:`LEASE_MS`) runs out without a
keep-alive (one every ``LEASE_MS / KEEP_ALIVES_PER_LEASE``). Its liveliness tokens vanish with
it.

Zenoh's shared memory is off. Its default (lazy, 16 MiB pool, every message over 3 KiB
copied into it between processes on one machine) sets the pool up the first time a message
crosses the threshold — an 8-vehicle plan does — and each process then zeroes and locks
16 MiB: with 8 vehicles sharing 2 cores that stalled every setpoint stream for 250-500 ms at
the first plan. The swarm's messages are a few KiB at 20 Hz, where a copy over loopback TCP
costs nothing, and agents on separate vehicles never share memory anyway.

``configs/zenoh/peer_loopback.json5`` is what :func:`session_config` builds, with comments.

When a user config file is given it is used as it is (router, several machines, TLS): the
defaults above apply only to loopback runs.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from flightsw.errors import UsageError

DEFAULT_BASE_PORT = 7447
"""Participant k listens on 7447 + k (k >= 1): 7447 itself stays free for a zenohd router."""
LEASE_MS = 1000
"""A peer silent this long is declared dead (zenoh's default is 10 s)."""
KEEP_ALIVES_PER_LEASE = 4
CONNECT_RETRY = {"period_init_ms": 100, "period_max_ms": 1000, "period_increase_factor": 2}
"""Back-off of connection attempts to a peer that is not up (yet, or any more)."""


@dataclass(frozen=True)
class Participants:
    """Participant numbers of a run with ``swarm_size`` vehicles (ids 1..swarm_size)."""

    swarm_size: int

    def __post_init__(self) -> None:
        if not 1 <= self.swarm_size <= 256:
            raise ValueError(f"swarm size {self.swarm_size} outside 1..256")

    def agent(self, vehicle_id: int) -> int:
        if not 1 <= vehicle_id <= self.swarm_size:
            raise ValueError(f"vehicle id {vehicle_id} outside 1..{self.swarm_size}")
        return vehicle_id

    @property
    def world(self) -> int:
        return self.swarm_size + 1

    @property
    def autopilot(self) -> int:
        return self.swarm_size + 2

    @property
    def ground_station(self) -> int:
        return self.swarm_size + 3

    @property
    def all(self) -> tuple[int, ...]:
        return tuple(range(1, self.swarm_size + 4))


def endpoint(base_port: int, participant: int) -> str:
    """The loopback TCP endpoint participant ``participant`` listens on."""
    port = base_port + participant
    if not 1 <= port <= 65535:
        raise ValueError(f"port {port} (base {base_port} + {participant}) out of range")
    return f"tcp/127.0.0.1:{port}"


def dialled(participant: int | None, peers: Sequence[int]) -> list[int]:
    """The peers ``participant`` connects to: those with a lower number (every one for a
    participant that only connects, ``None``); the others connect to it. Two peers that both
    dial each other share one transport over two links, and when one side's lease runs out
    first (a peer stopped for longer than the lease) its reconnection is merged into the other
    side's stale transport, which then never declares its subscribers and liveliness tokens
    again: the pair stays split until a restart (zenoh issue 2806). Dialling one way, the
    reconnection is refused while the stale link lives and opens a new session once it
    expires."""
    return [p for p in sorted(set(peers)) if participant is None or p < participant]


def loopback_settings(
    participant: int | None, base_port: int, peers: Sequence[int]
) -> dict[str, Any]:
    """The config tree of a loopback participant (``None``: listens nowhere, only connects,
    for a short-lived tool such as ``flightsw command``), connecting to the peers it dials
    (:func:`dialled`)."""
    connect = [endpoint(base_port, p) for p in dialled(participant, peers)]
    listen = [] if participant is None else [endpoint(base_port, participant)]
    return {
        "mode": "peer",
        "listen": {"endpoints": listen},
        "connect": {
            "endpoints": connect,
            # -1 with exit_on_failure false: zenoh.open() returns after the first attempt and
            # peers not up yet are retried in the background, for ever, with the back-off
            # below (0 would mean a single attempt: a peer started later is never reached
            # unless it connects itself).
            "timeout_ms": -1,
            "exit_on_failure": False,
            "retry": dict(CONNECT_RETRY),
        },
        "scouting": {
            # Nothing to scout for: do not make zenoh.open() wait the default 500 ms.
            "delay": 0,
            "multicast": {"enabled": False},
            # Every pair is connected already (one side dials); gossip would only add
            # connection attempts the other way (and reach for endpoints nobody configured).
            "gossip": {"enabled": False},
        },
        "transport": {
            "link": {"tx": {"lease": LEASE_MS, "keep_alive": KEEP_ALIVES_PER_LEASE}},
            "shared_memory": {"enabled": False},
        },
    }


def session_config(
    participant: int | None,
    base_port: int = DEFAULT_BASE_PORT,
    peers: Sequence[int] = (),
    config_file: str | Path | None = None,
):
    """A :class:`zenoh.Config`: ``config_file`` as it is if given, else the loopback default
    of ``participant`` connecting to ``peers`` (participant numbers, self excluded)."""
    import zenoh

    if config_file is not None:
        return _from_file(config_file)
    return zenoh.Config.from_json5(json.dumps(loopback_settings(participant, base_port, peers)))


def open_session(
    participant: int | None,
    swarm_size: int,
    base_port: int = DEFAULT_BASE_PORT,
    config_file: str | Path | None = None,
):
    """An open :class:`zenoh.Session` of ``participant`` in a run of ``swarm_size`` vehicles
    (loopback default connecting to every other participant, or ``config_file``)."""
    import zenoh

    peers = Participants(swarm_size).all
    if config_file is None and not (base_port >= 1 and base_port + max(peers) <= 65535):
        raise UsageError(f"Zenoh base port {base_port}: ports out of range")
    try:
        return zenoh.open(session_config(participant, base_port, peers, config_file))
    except zenoh.ZError as exc:
        raise UsageError(f"cannot open the Zenoh session: {exc}") from None


def endpoints_config(
    config_file: str | Path | None = None,
    listen: Sequence[str] | None = None,
    connect: Sequence[str] | None = None,
):
    """A :class:`zenoh.Config` from explicit endpoints: ``config_file`` (as it is) or the
    loopback defaults (peer mode, no scouting, short lease), with ``listen`` and ``connect``
    endpoints replacing the file's when given."""
    import zenoh

    if config_file is not None:
        conf = _from_file(config_file)
    else:
        conf = zenoh.Config.from_json5(json.dumps(loopback_settings(None, DEFAULT_BASE_PORT, ())))
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    return conf


def _from_file(config_file: str | Path):
    import zenoh

    path = Path(config_file)
    if not path.is_file():
        raise UsageError(f"{path}: no such Zenoh config file")
    try:
        return zenoh.Config.from_file(str(path))
    except zenoh.ZError as exc:
        raise UsageError(f"{path}: not a usable Zenoh config: {exc}") from None


def add_zenoh_arguments(parser: argparse.ArgumentParser) -> None:
    """The Zenoh flags every command that joins a swarm shares."""
    parser.add_argument(
        "--zenoh-config",
        type=Path,
        metavar="FILE",
        help="Zenoh JSON5 config (router, several machines); default: loopback peers",
    )
    parser.add_argument(
        "--zenoh-port",
        type=int,
        default=DEFAULT_BASE_PORT,
        metavar="PORT",
        help=f"loopback peers: participant k listens on PORT+k (default {DEFAULT_BASE_PORT})",
    )


def session_from_args(args: argparse.Namespace, participant: int | None, swarm_size: int):
    """The open session the shared flags ask for (see :func:`add_zenoh_arguments`)."""
    return open_session(participant, swarm_size, args.zenoh_port, args.zenoh_config)
