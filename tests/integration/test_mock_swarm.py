"""Three vehicles in one mock process, three MAVSDK instances: each talks to its own vehicle
only, each vehicle flies its own square from its own home, and Zenoh carries the truth."""

from __future__ import annotations

import asyncio
import json
import math
import signal
import threading
import time

import numpy as np
import pymap3d
import pytest
import zenoh
from mavsdk.asyncio.plugins.offboard import PositionNedYaw
from mavsdk.asyncio.plugins.telemetry import FlightMode, LandedState

from flightsw.keys import truth_key
from flightsw.scenario_file import load_scenario
from sitl.mock_autopilot.truth import TRUTH_SCHEMA_VERSION, decode_truth
from sitl.spawn import scenario_spawn_ne_m
from tests.conftest import SCENARIOS
from tests.integration.conftest import mock_args
from tests.integration.mock_support import Drone, wait_for

pytestmark = pytest.mark.slow


class TruthListener:
    """A Zenoh peer (multicast scouting off) connected to the mock's endpoint."""

    def __init__(self, endpoint: str, key: str) -> None:
        conf = zenoh.Config()
        conf.insert_json5("mode", '"peer"')
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
        self._lock = threading.Lock()
        self.samples: list[tuple[float, str, bytes]] = []
        self.session = zenoh.open(conf)
        self.sub = self.session.declare_subscriber(key, self._on_sample)

    def _on_sample(self, sample) -> None:
        with self._lock:
            self.samples.append((time.monotonic(), str(sample.key_expr), sample.payload.to_bytes()))

    def snapshot(self) -> list[tuple[float, str, bytes]]:
        with self._lock:
            return list(self.samples)

    def close(self) -> None:
        self.sub.undeclare()
        self.session.close()


def test_three_vehicles_no_crosstalk_own_squares_and_truth(start_mock, ports):
    scenario = load_scenario(SCENARIOS / "paper_v3.toml")
    spawn = scenario_spawn_ne_m(scenario)
    lat0, lon0, h0 = scenario.mission.origin_lla
    endpoint = f"tcp/127.0.0.1:{ports['zenoh']}"
    mock = start_mock(
        *mock_args(ports, 3, "--gps-fix-delay", "0.5", "--zenoh-listen", endpoint),
        "--scenario",
        str(SCENARIOS / "paper_v3.toml"),
        "--swarm",
        "test3",
    )
    truth = TruthListener(endpoint, truth_key("test3", "*"))

    async def scenario_run() -> None:
        drones = await asyncio.gather(*(Drone.connect(ports["base"] + i) for i in range(3)))
        try:
            for i, drone in enumerate(drones):
                systems = await drone.mavsdk.get_systems()
                assert len(systems) == 1, f"MAVSDK on port {drone.port} sees {len(systems)}"
                assert await drone.system.get_system_id() == i + 1
            await asyncio.gather(*(d.wait_healthy() for d in drones))

            # Each vehicle's home is its own spawn point of the scenario.
            for i, drone in enumerate(drones):
                home = await drone.telemetry.home()
                lat, lon, alt = pymap3d.ned2geodetic(spawn[i, 0], spawn[i, 1], 0.0, lat0, lon0, h0)
                n, e, _ = pymap3d.geodetic2ned(
                    home.latitude_deg, home.longitude_deg, home.absolute_altitude_m, lat, lon, alt
                )
                assert math.hypot(n, e) < 0.05, f"vehicle {i + 1} home off by {math.hypot(n, e)}"
                assert (await drone.ned())[:2] == pytest.approx((0.0, 0.0), abs=1e-3)

            await asyncio.gather(*(d.arm_and_takeoff() for d in drones))
            for d in drones:
                n, e, dn = await d.ned()
                await d.offboard.set_position_ned(PositionNedYaw(n, e, dn, 0.0))
                await d.offboard.start()
            await asyncio.gather(*(d.wait_mode(FlightMode.OFFBOARD) for d in drones))

            # Different squares at once: a setpoint reaching the wrong vehicle would show.
            sides = (3.0, -3.0, 4.0)
            results = await asyncio.gather(
                *(d.fly_square(side, tol_m=0.5) for d, side in zip(drones, sides, strict=True))
            )
            for (corners, reached), side in zip(results, sides, strict=True):
                assert corners[1][0] - corners[0][0] == 0 and corners[0][0] != corners[3][0]
                assert abs(corners[1][1] - corners[0][1]) == abs(side)
                for c, r in zip(corners, reached, strict=True):
                    assert math.dist(c, r) <= 0.5

            # Global and local positions agree, and the truth is spawn + local position.
            await asyncio.gather(
                *(d.offboard.set_position_ned(PositionNedYaw(1.0, 2.0, -3.0, 0.0)) for d in drones)
            )
            await asyncio.gather(*(d.wait_at((1.0, 2.0, -3.0), 0.05, 20) for d in drones))
            for i, d in enumerate(drones):
                local = np.array(await d.ned())
                pos = await d.telemetry.position()
                home = await d.telemetry.home()
                n, e, dd = pymap3d.geodetic2ned(
                    pos.latitude_deg,
                    pos.longitude_deg,
                    pos.absolute_altitude_m,
                    home.latitude_deg,
                    home.longitude_deg,
                    home.absolute_altitude_m,
                )
                assert np.allclose((n, e, dd), local, atol=0.1), (i, (n, e, dd), local)
                assert pos.relative_altitude_m == pytest.approx(-local[2], abs=0.05)
                latest = _latest_truth(truth.snapshot(), i + 1)
                assert latest is not None, f"no truth for vehicle {i + 1}"
                expected = np.array([spawn[i, 0], spawn[i, 1], 0.0]) + local
                assert np.allclose(latest.pos_ned_m, expected, atol=0.15), (latest, expected)

            for d in drones:
                await d.offboard.stop()
                await d.action.land()
            await asyncio.gather(
                *(d.wait_landed_state(LandedState.ON_GROUND, timeout_s=20) for d in drones)
            )
        finally:
            for d in drones:
                await d.close()

    try:
        asyncio.run(scenario_run())
        samples = truth.snapshot()
    finally:
        truth.close()
    assert mock.stop() == 0

    by_id: dict[int, list[float]] = {}
    for t, key, payload in samples:
        msg = decode_truth(payload)
        assert msg.v == TRUTH_SCHEMA_VERSION
        assert key == truth_key("test3", msg.id)
        by_id.setdefault(msg.id, []).append(t)
    assert sorted(by_id) == [1, 2, 3]
    for vid, times in by_id.items():
        span = times[-1] - times[0]
        rate = (len(times) - 1) / span
        assert 15.0 <= rate <= 60.0, f"truth of {vid} at {rate:.1f} Hz"


def _latest_truth(samples, vid: int):
    for _, _, payload in reversed(samples):
        msg = decode_truth(payload)
        if msg.id == vid:
            return msg
    return None


def test_truth_on_flagged_endpoint_sim_time_speedup_and_sigterm(start_mock, ports):
    """Truth arrives on the endpoint given by flag, its clock runs ``--speedup`` times the
    wall clock, and SIGTERM stops the process cleanly."""
    endpoint = f"tcp/127.0.0.1:{ports['zenoh']}"
    mock = start_mock(
        *mock_args(ports, 2, "--zenoh-listen", endpoint, "--spawn", "0,0;5,5", "--speedup", "3")
    )
    truth = TruthListener(endpoint, truth_key("mock", "*"))

    async def got_both() -> bool:
        ids = {decode_truth(p).id for _, _, p in truth.snapshot()}
        return ids == {1, 2}

    async def two_seconds_of_truth() -> bool:
        samples = truth.snapshot()
        return samples[-1][0] - samples[0][0] >= 2.0

    try:
        asyncio.run(wait_for(got_both, 10, "truth of vehicles 1 and 2"))
        asyncio.run(wait_for(two_seconds_of_truth, 10, "2 s of truth samples"))
        samples = truth.snapshot()
    finally:
        truth.close()
    assert mock.stop(signal.SIGTERM) == 0
    assert "stopping" in mock.log_text()
    msgs = [decode_truth(p) for _, _, p in samples]
    ones = [(t, decode_truth(p)) for t, _, p in samples if decode_truth(p).id == 1]
    (wall0, m0), (wall1, m1) = ones[0], ones[-1]
    assert (m1.t_s - m0.t_s) / (wall1 - wall0) == pytest.approx(3.0, rel=0.15)
    second = [m for m in msgs if m.id == 2][-1]
    assert second.pos_ned_m == pytest.approx((5.0, 5.0, 0.0), abs=0.01)
    assert second.vel_ned_m_s == pytest.approx((0.0, 0.0, 0.0), abs=1e-6)
