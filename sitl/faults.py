"""User-space network faults for flights on loopback (the kernel's netem needs privileges).

:class:`UdpRelay` stands on a MAVLink link where the autopilot sends its API link: the
autopilot sends to the relay's port, the relay forwards to the agent (MAVSDK listening,
``udpin``), and the agent's replies, addressed to the relay's forwarding socket, go back to
whoever last wrote to the relay. It drops, duplicates, reorders and delays datagrams both
ways (:class:`LinkFaults`), drawn from one seeded generator per direction.

:class:`TcpRelay` stands on a Zenoh link: a peer dials the relay instead of the listener it
forwards to. It delays every chunk, in order (:class:`StreamFaults`), and on demand stalls
the link (up, but nothing moves) or resets every connection.

    flightsw sim SCENARIO --mavlink-faults drop=0.2,duplicate=0.05,reorder=0.05,jitter_s=0.02
    python -m sitl.faults tcp --listen 7460 --forward 7448 --faults latency_s=0.05,jitter_s=0.1
"""

from __future__ import annotations

import contextlib
import heapq
import math
import queue
import random
import selectors
import socket
import threading
import time
from dataclasses import dataclass, field, fields
from typing import Any

from flightsw.errors import UsageError


def _parse_spec(text: str, known: list[str], what: str) -> dict[str, Any]:
    """``KEY=VALUE,...`` into numbers (``seed`` an int), each key one of ``known``."""
    values: dict[str, Any] = {}
    for item in filter(None, (part.strip() for part in text.split(","))):
        key, eq, raw = item.partition("=")
        if not eq or key not in known:
            raise UsageError(
                f"{what} {item!r}: expected KEY=VALUE with KEY one of {', '.join(known)}"
            )
        try:
            values[key] = int(raw) if key == "seed" else float(raw)
        except ValueError:
            raise UsageError(f"{what} {key}={raw!r}: not a number") from None
    return values


def _check_seconds(faults: object, names: tuple[str, ...], what: str) -> None:
    for name in names:
        value = getattr(faults, name)
        if not (math.isfinite(value) and 0.0 <= value <= 10.0):
            raise UsageError(f"{what} {name}={value}: allowed 0..10 s")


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
        _check_seconds(self, ("delay_s", "jitter_s"), "MAVLink fault")

    @classmethod
    def parse(cls, text: str) -> LinkFaults:
        """``drop=0.2,duplicate=0.05,...`` (keys: the field names)."""
        return cls(**_parse_spec(text, [f.name for f in fields(cls)], "MAVLink fault"))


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


@dataclass(frozen=True)
class StreamFaults:
    """What happens to a TCP link (a Zenoh link): every chunk is delayed, in order."""

    latency_s: float = 0.0
    jitter_s: float = 0.0
    """Up to this much more per chunk, uniformly; chunks never overtake each other."""
    seed: int = 0

    @classmethod
    def parse(cls, text: str) -> StreamFaults:
        """``latency_s=0.05,jitter_s=0.1,seed=1`` (keys: the field names)."""
        return cls(**_parse_spec(text, [f.name for f in fields(cls)], "link fault"))

    def __post_init__(self) -> None:
        _check_seconds(self, ("latency_s", "jitter_s"), "link fault")


class TcpRelay(threading.Thread):
    """Relays TCP connections made to ``listen_port`` to ``forward_port`` on 127.0.0.1, with
    ``faults`` on both directions; :meth:`stall` holds every byte for a while (the link is
    up but nothing moves, as on a radio fade) and :meth:`reset` closes every connection."""

    def __init__(self, listen_port: int, forward_port: int, faults: StreamFaults) -> None:
        super().__init__(daemon=True, name=f"tcp-relay-{listen_port}")
        self.port = listen_port
        self.faults = faults
        self._rng = random.Random(faults.seed)
        self._server = socket.create_server(("127.0.0.1", listen_port))
        self._server.settimeout(0.1)
        self._forward = ("127.0.0.1", forward_port)
        self._lock = threading.Lock()
        self._conns: list[socket.socket] = []
        self._stalled_until = 0.0
        self._closing = threading.Event()
        self.connections = 0
        self.resets = 0

    def stall(self, seconds: float) -> None:
        with self._lock:
            self._stalled_until = max(self._stalled_until, time.monotonic() + seconds)

    def reset(self) -> None:
        with self._lock:
            conns, self._conns = self._conns, []
            self.resets += 1
        for c in conns:
            with contextlib.suppress(OSError):
                c.shutdown(socket.SHUT_RDWR)
            c.close()

    def close(self) -> None:
        self._closing.set()
        self.reset()
        self.join(2.0)
        self._server.close()

    def run(self) -> None:
        while not self._closing.is_set():
            try:
                inner, _ = self._server.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            try:
                outer = socket.create_connection(self._forward, timeout=2.0)
            except OSError:
                inner.close()
                continue
            outer.settimeout(None)
            with self._lock:
                self._conns += [inner, outer]
                self.connections += 1
            for a, b in ((inner, outer), (outer, inner)):
                held: queue.Queue[tuple[float, bytes] | None] = queue.Queue()
                threading.Thread(target=self._read, args=(a, held), daemon=True).start()
                threading.Thread(target=self._write, args=(b, held), daemon=True).start()

    def _read(self, src: socket.socket, held: queue.Queue[tuple[float, bytes] | None]) -> None:
        """Stamp each chunk from ``src`` with the time it is due (in order) for the writer."""
        f, last_due = self.faults, 0.0
        try:
            while data := src.recv(65536):
                with self._lock:
                    jitter = self._rng.uniform(0.0, f.jitter_s)
                last_due = max(time.monotonic() + f.latency_s + jitter, last_due)
                held.put((last_due, data))
        except OSError:
            pass
        held.put(None)

    def _write(self, dst: socket.socket, held: queue.Queue[tuple[float, bytes] | None]) -> None:
        """Send each chunk when it is due and the link is not stalled."""
        try:
            while (item := held.get()) is not None:
                due, data = item
                while (wait := max(due, self._stalled_until) - time.monotonic()) > 0.0:
                    time.sleep(min(wait, 0.05))  # a stall may start or end meanwhile
                dst.sendall(data)
        except OSError:
            pass
        with contextlib.suppress(OSError):
            dst.shutdown(socket.SHUT_RDWR)


def main(argv: list[str] | None = None) -> int:
    """``python -m sitl.faults udp|tcp --listen PORT --forward PORT [--faults SPEC]``: one
    relay on loopback until Ctrl-C, for a stack started by hand (PX4 SITL told to send to
    the relay's port, or a Zenoh peer told to dial it)."""
    import argparse

    parser = argparse.ArgumentParser(prog="python -m sitl.faults", description=main.__doc__)
    parser.add_argument("kind", choices=["udp", "tcp"], help="udp: a MAVLink link; tcp: Zenoh")
    parser.add_argument("--listen", type=int, required=True, help="port the relay listens on")
    parser.add_argument("--forward", type=int, required=True, help="port it forwards to")
    parser.add_argument(
        "--faults", default="",
        help="udp: drop=,duplicate=,reorder=,delay_s=,jitter_s=,seed=; "
        "tcp: latency_s=,jitter_s=,seed=",
    )  # fmt: skip
    parser.add_argument("--stall-every-s", type=float, default=0.0,
                        help="tcp: hold the link for --stall-s this often (0: never)")  # fmt: skip
    parser.add_argument("--stall-s", type=float, default=2.0)
    args = parser.parse_args(argv)
    relay: UdpRelay | TcpRelay
    try:
        if args.kind == "udp":
            relay = UdpRelay(args.listen, args.forward, LinkFaults.parse(args.faults))
        else:
            relay = TcpRelay(args.listen, args.forward, StreamFaults.parse(args.faults))
    except UsageError as exc:
        parser.error(str(exc))
    relay.start()
    print(f"relaying {args.kind} 127.0.0.1:{args.listen} -> 127.0.0.1:{args.forward}", flush=True)
    try:
        while True:
            time.sleep(args.stall_every_s or 5.0)
            if isinstance(relay, TcpRelay):
                if args.stall_every_s:
                    relay.stall(args.stall_s)
                print(f"connections {relay.connections}, resets {relay.resets}", flush=True)
            else:
                print(f"to agent {relay.to_agent.counters}, back {relay.to_autopilot.counters}",
                      flush=True)  # fmt: skip
    except KeyboardInterrupt:
        relay.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
