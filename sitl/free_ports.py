"""Free loopback ports for processes started on one machine (tests, benchmarks, tools).

A port is free when it can be bound now; nothing reserves it, so take blocks just before the
processes that bind them start.
"""

from __future__ import annotations

import socket


def _free(port: int, kind: socket.SocketKind, host: str) -> bool:
    with socket.socket(socket.AF_INET, kind) as s:
        try:
            s.bind((host, port))
        except OSError:
            return False
    return True


def _free_block(n: int, kind: socket.SocketKind, host: str, attempts: int = 200) -> int:
    for _ in range(attempts):
        with socket.socket(socket.AF_INET, kind) as s:
            s.bind((host, 0))
            base = s.getsockname()[1]
        if base + n < 65535 and all(_free(base + k, kind, host) for k in range(n)):
            return base
    raise RuntimeError(f"no block of {n} free {kind.name} ports")


def free_udp_block(n: int) -> int:
    """First port of ``n`` consecutive UDP ports that are free now."""
    return _free_block(n, socket.SOCK_DGRAM, "0.0.0.0")


def free_tcp_block(n: int) -> int:
    """First port of ``n`` consecutive loopback TCP ports that are free now."""
    return _free_block(n, socket.SOCK_STREAM, "127.0.0.1")


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
