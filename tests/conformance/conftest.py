"""One vehicle to check PX4's behaviour on: the mock autopilot, and a real PX4 SIH instance
when ``FLIGHTSW_PX4_PORT`` names its MAVSDK port (e.g. 14540 for instance 0 of
``python -m sitl.px4_sih``; fresh from boot, on the ground and disarmed)."""

from __future__ import annotations

import os
from collections.abc import Iterator

import pytest

from tests.integration.conftest import free_udp_block, mock_args, start_mock  # noqa: F401

PX4_PORT_ENV = "FLIGHTSW_PX4_PORT"


@pytest.fixture(params=["mock", "px4"])
def api_port(request, start_mock) -> Iterator[int]:  # noqa: F811
    """The UDP port MAVSDK listens on for the vehicle under test."""
    if request.param == "px4":
        port = os.environ.get(PX4_PORT_ENV)
        if not port:
            pytest.skip(
                f"set {PX4_PORT_ENV}=14540 to run against a PX4 SIH instance "
                "(python -m sitl.px4_sih SCENARIO --px4 PX4_ROOT)"
            )
        yield int(port)
        return
    base = free_udp_block(9)
    ports = {"base": base, "gcs": base + 4, "local": base + 5}
    mock = start_mock(*mock_args(ports, 1, "--no-truth", "--gps-fix-delay", "0.5"))
    yield base
    assert mock.stop() == 0
