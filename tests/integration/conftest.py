"""Fixtures for the mock autopilot's integration tests: free ports and the mock process.

The mock runs as a real subprocess (``python -m flightsw mock-autopilot ...``) on ports the
OS reports free; its log goes to a file the test can read after it has stopped.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from sitl.free_ports import free_tcp_block, free_tcp_port, free_udp_block

ROOT = Path(__file__).resolve().parents[2]

__all__ = ["free_tcp_block", "free_tcp_port", "free_udp_block"]


class MockProcess:
    """A running ``flightsw mock-autopilot``."""

    def __init__(self, args: list[str], log_path: Path) -> None:
        self.args = args
        self.log_path = log_path
        self._log = open(log_path, "wb")  # noqa: SIM115 - closed in stop()
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "flightsw", "mock-autopilot", *args],
            cwd=ROOT,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            env=env,
        )

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, sig: int = signal.SIGINT, timeout_s: float = 10.0) -> int:
        """Send ``sig`` and wait; returns the exit status (kills after ``timeout_s``)."""
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        self._log.close()
        return self.proc.returncode

    def log_text(self) -> str:
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text(errors="replace")


@pytest.fixture
def start_mock(tmp_path: Path) -> Iterator:
    """``start_mock(*args) -> MockProcess``; every process started is stopped at teardown."""
    started: list[MockProcess] = []

    def start(*args: str) -> MockProcess:
        proc = MockProcess(list(args), tmp_path / f"mock{len(started)}.log")
        started.append(proc)
        return proc

    yield start
    for proc in started:
        with contextlib.suppress(OSError):
            proc.stop(signal.SIGKILL if proc.alive() else signal.SIGINT, timeout_s=5)


@pytest.fixture
def ports() -> dict[str, int]:
    """A free block for up to 4 vehicles (API and local ports), a GCS port and a Zenoh TCP
    port."""
    base = free_udp_block(9)
    return {"base": base, "gcs": base + 4, "local": base + 5, "zenoh": free_tcp_port()}


def mock_args(ports: dict[str, int], count: int, *extra: str) -> list[str]:
    return [
        "--count",
        str(count),
        "--base-port",
        str(ports["base"]),
        "--gcs-port",
        str(ports["gcs"]),
        "--local-base-port",
        str(ports.get("local", 0)),
        *extra,
    ]
