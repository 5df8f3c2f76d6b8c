"""Helpers of the Zenoh tests: a free block of loopback TCP ports, sessions that are closed at
teardown, and polling a condition under a deadline."""

from __future__ import annotations

import contextlib
import socket
import time
from collections.abc import Callable, Iterator, Sequence

import pytest
import zenoh

from flightsw.zenoh_config import session_config


def _tcp_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def free_tcp_block(n: int, attempts: int = 200) -> int:
    """First port of ``n`` consecutive loopback TCP ports that are free now."""
    for _ in range(attempts):
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            s.bind(("127.0.0.1", 0))
            base = s.getsockname()[1]
        if base + n < 65535 and all(_tcp_free(base + k) for k in range(n)):
            return base
    raise RuntimeError(f"no block of {n} free TCP ports")


def poll(probe: Callable[[], object], timeout_s: float, what: str, every_s: float = 0.01):
    """``probe()`` until truthy (returned); fail after ``timeout_s``."""
    end = time.monotonic() + timeout_s
    last = None
    while time.monotonic() < end:
        last = probe()
        if last:
            return last
        time.sleep(every_s)  # polling interval, not a stand-in for an event
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what} (last: {last!r})")


@pytest.fixture
def open_session() -> Iterator[Callable[..., zenoh.Session]]:
    """``open_session(participant, base_port, peers)``: a loopback session, closed at teardown."""
    opened: list[zenoh.Session] = []

    def open_(participant: int | None, base_port: int, peers: Sequence[int]) -> zenoh.Session:
        session = zenoh.open(session_config(participant, base_port, peers))
        opened.append(session)
        return session

    yield open_
    for session in opened:
        with contextlib.suppress(zenoh.ZError):
            session.close()
