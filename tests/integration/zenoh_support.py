"""Helpers of the Zenoh tests: sessions that are closed at teardown, and polling a condition
under a deadline."""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterator, Sequence

import pytest
import zenoh

from flightsw.zenoh_config import session_config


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
