"""User-space network faults on a MAVLink link: a UDP relay that drops, duplicates, reorders
and delays datagrams, for flights on loopback (the kernel's netem needs privileges).

The relay stands where the autopilot sends its API link: the autopilot sends to the relay's
port, the relay forwards to the agent (MAVSDK listening, ``udpin``), and the agent's replies,
addressed to the relay's forwarding socket, go back to whoever last wrote to the relay. Faults
apply to both directions, drawn from one seeded generator per direction.

    flightsw sim SCENARIO --mavlink-faults drop=0.2,duplicate=0.05,reorder=0.05,jitter_s=0.02
"""

from __future__ import annotations

import heapq
import math
import random
import selectors
import socket
import threading
import time
from dataclasses import dataclass, field, fields

from flightsw.errors import UsageError


@dataclass(frozen=True)
class LinkFaults:
    """What happens to each datagram, in each direction."""

    drop: float = 0.0
    """Probability that it is lost."""
    duplicate: float = 0.0
    """Probability that it arrives twice."""
    reorder: float = 0.0
    """Probability that it is held back and arrives after the next one."""
    delay_s: float = 0.0
    """Added to every datagram."""
    jitter_s: float = 0.0
    """Up to this much more, uniformly (datagrams may overtake each other by it)."""
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("drop", "duplicate", "reorder"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise UsageError(f"MAVLink fault {name}={value}: allowed 0..1")
        for name in ("delay_s", "jitter_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 <= value <= 10.0):
                raise UsageError(f"MAVLink fault {name}={value}: allowed 0..10 s")

    @classmethod
    def parse(cls, text: str) -> LinkFaults:
        """``drop=0.2,duplicate=0.05,...`` (keys: the field names)."""
        known = {f.name: f.type for f in fields(cls)}
        values: dict[str, float | int] = {}
        for item in filter(None, (part.strip() for part in text.split(","))):
            key, eq, raw = item.partition("=")
            if not eq or key not in known:
                raise UsageError(
                    f"MAVLink fault {item!r}: expected KEY=VALUE with KEY one of {', '.join(known)}"
                )
            try:
                values[key] = int(raw) if key == "seed" else float(raw)
            except ValueError:
                raise UsageError(f"MAVLink fault {key}={raw!r}: not a number") from None
        return cls(**values)  # type: ignore[arg-type]


@dataclass
class RelayCounters:
    passed: int = 0
    dropped: int = 0
    duplicated: int = 0
    reordered: int = 0


@dataclass
class _Direction:
    rng: random.Random
    counters: RelayCounters = field(default_factory=RelayCounters)
    held: list[bytes] = field(default_factory=list)
    """Datagrams (a duplicated one twice) held back until the next one has gone out."""


class UdpRelay(threading.Thread):
    """Relays between the port it listens on (``listen_port``) and ``forward_port`` on
    127.0.0.1, with ``faults`` on both directions. Stop with :meth:`close`."""

    def __init__(self, listen_port: int, forward_port: int, faults: LinkFaults) -> None:
        super().__init__(daemon=True, name=f"udp-relay-{listen_port}")
        self.faults = faults
        self._outer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._outer.bind(("127.0.0.1", listen_port))
        self._inner = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._inner.bind(("127.0.0.1", 0))
        self._forward = ("127.0.0.1", forward_port)
        self._outer_peer: tuple[str, int] | None = None
        self.to_agent = _Direction(random.Random(faults.seed * 2 + 1))
        self.to_autopilot = _Direction(random.Random(faults.seed * 2 + 2))
        self._queue: list[tuple[float, int, int, bytes]] = []  # (due, order, direction, data)
        self._order = 0
        self._closing = threading.Event()

    def close(self) -> None:
        self._closing.set()
        self.join(2.0)
        self._outer.close()
        self._inner.close()

    def run(self) -> None:
        sel = selectors.DefaultSelector()
        sel.register(self._outer, selectors.EVENT_READ, 0)
        sel.register(self._inner, selectors.EVENT_READ, 1)
        while not self._closing.is_set():
            now = time.monotonic()
            while self._queue and self._queue[0][0] <= now:
                _, _, direction, data = heapq.heappop(self._queue)
                self._deliver(direction, data)
            wait = min(0.05, self._queue[0][0] - now) if self._queue else 0.05
            for key, _ in sel.select(max(0.0, wait)):
                sock = key.fileobj
                assert isinstance(sock, socket.socket)
                try:
                    data, addr = sock.recvfrom(65535)
                except OSError:
                    continue
                if key.data == 0:
                    self._outer_peer = addr
                    self._admit(0, data)
                else:
                    self._admit(1, data)
        sel.close()

    def _admit(self, direction: int, data: bytes) -> None:
        """Apply the faults to one datagram arriving in ``direction`` (0: to the agent)."""
        d = self.to_agent if direction == 0 else self.to_autopilot
        f, rng = self.faults, d.rng
        if rng.random() < f.drop:
            d.counters.dropped += 1
            return
        copies = 2 if rng.random() < f.duplicate else 1
        d.counters.duplicated += copies - 1
        if not d.held and rng.random() < f.reorder:
            d.held = [data] * copies  # they go out after the next one
            d.counters.reordered += 1
            return
        out = [data] * copies + d.held
        d.held = []
        for item in out:
            due = time.monotonic() + f.delay_s + rng.uniform(0.0, f.jitter_s)
            self._order += 1
            heapq.heappush(self._queue, (due, self._order, direction, item))

    def _deliver(self, direction: int, data: bytes) -> None:
        d = self.to_agent if direction == 0 else self.to_autopilot
        try:
            if direction == 0:
                self._inner.sendto(data, self._forward)
            elif self._outer_peer is not None:
                self._outer.sendto(data, self._outer_peer)
            else:
                return
        except OSError:
            return
        d.counters.passed += 1
