"""Free loopback ports for processes started on one machine (tests, benchmarks, tools).

A port is free when it can be bound now; nothing reserves it, so take blocks just before the
processes that bind them start.
"""

from __future__ import annotations

import random
import socket
from collections.abc import Collection
from pathlib import Path


def _free(port: int, kind: socket.SocketKind, host: str) -> bool:
    with socket.socket(socket.AF_INET, kind) as s:
        try:
            s.bind((host, port))
        except OSError:
            return False
    return True


def _ephemeral_range() -> tuple[int, int]:
    """The ports the kernel hands out to outgoing connections (Linux; its default elsewhere)."""
    try:
        text = Path("/proc/sys/net/ipv4/ip_local_port_range").read_text()
        low, high = (int(x) for x in text.split())
    except (OSError, ValueError):
        return 32768, 60999
    return low, high


def _free_block(
    n: int,
    kind: socket.SocketKind,
    host: str,
    avoid: Collection[int] = (),
    attempts: int = 200,
) -> int:
    """A block outside the ephemeral range where it fits: a port inside it can be taken by
    an outgoing connection (one participant dialling another) in the moment before its own
    listener binds it. No port of it is in ``avoid`` (ports taken for processes that have
    not bound them yet)."""
    low, high = _ephemeral_range()
    spans = [(lo, hi) for lo, hi in ((10000, low - 1), (high + 1, 65535)) if hi - lo > 4 * n]
    pick = random.SystemRandom()
    for _ in range(attempts):
        if spans:
            lo, hi = pick.choice(spans)
            base = pick.randint(lo, hi - n)
        else:
            with socket.socket(socket.AF_INET, kind) as s:
                s.bind((host, 0))
                base = s.getsockname()[1]
        block = range(base, base + n)
        if any(port in avoid for port in block):
            continue
        if base + n < 65535 and all(_free(port, kind, host) for port in block):
            return base
    raise RuntimeError(f"no block of {n} free {kind.name} ports")


def free_udp_block(n: int, avoid: Collection[int] = ()) -> int:
    """First port of ``n`` consecutive UDP ports that are free now, none in ``avoid``."""
    return _free_block(n, socket.SOCK_DGRAM, "0.0.0.0", avoid)


def free_tcp_block(n: int, avoid: Collection[int] = ()) -> int:
    """First port of ``n`` consecutive loopback TCP ports that are free now, none in
    ``avoid``."""
    return _free_block(n, socket.SOCK_STREAM, "127.0.0.1", avoid)


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
