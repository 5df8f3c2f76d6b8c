"""Twelve vehicles in one mock process, addressed as PX4 SITL addresses them: instances 9 to
11 share one API port, and each of twelve MAVSDK clients (the agent's autopilot link) flies
its own vehicle only, picked by system id."""

from __future__ import annotations

import asyncio
import math

import numpy as np
import pytest

from flightsw.autopilot import MavsdkAutopilot
from flightsw.px4_ports import agent_url, api_port
from sitl.free_ports import free_udp_block
from sitl.mock_autopilot.geodesy import DEFAULT_ORIGIN_LLA

pytestmark = pytest.mark.slow

N = 12
SPAWN = [(0.0, 4.0 * i) for i in range(N)]
"""Where ``--count`` puts the vehicles without a scenario: 4 m apart along east."""
FLY = {1: 3.0, 10: 4.0, 11: 5.0, 12: 6.0}
"""Vehicles told to take off, and to which altitude (m); the others stay on the ground."""


def test_twelve_vehicles_twelve_clients_shared_port_routed_by_system_id(start_mock):
    udp = free_udp_block(2 * N + 1)
    api, gcs, local = udp, udp + N, udp + N + 1
    assert api_port(11, api) == api_port(9, api) == api + 9  # as px4-rc.mavlink has it
    mock = start_mock(
        "--count", str(N), "--base-port", str(api), "--gcs-port", str(gcs),
        "--local-base-port", str(local), "--no-truth", "--gps-fix-delay", "0.5",
    )  # fmt: skip

    async def scenario() -> None:
        links = [MavsdkAutopilot(agent_url(i, api, local), system_id=i + 1) for i in range(N)]
        try:
            await asyncio.gather(*(a.connect(20.0) for a in links))
            await asyncio.gather(*(a.prepare(DEFAULT_ORIGIN_LLA, 20.0) for a in links))
            for i, a in enumerate(links):
                assert await a._system.get_system_id() == i + 1
                home = a.frame.home_in_swarm_ned_m
                assert math.dist(home[:2], SPAWN[i]) < 0.1, (i, home)  # its own vehicle
            await asyncio.gather(*(links[v - 1].take_off(alt, 30.0) for v, alt in FLY.items()))
            await asyncio.sleep(1.0)
            for i, a in enumerate(links):
                t = a.telemetry()
                assert t is not None
                want = FLY.get(i + 1, 0.0)
                assert -t.pos_ned_m[2] == pytest.approx(want, abs=0.5), (i + 1, t.pos_ned_m)
                assert np.linalg.norm(t.pos_ned_m[:2] - np.array(SPAWN[i])) < 0.5
        finally:
            for a in links:
                await a.close()

    asyncio.run(scenario())
    assert mock.stop() == 0
