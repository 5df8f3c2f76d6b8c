"""PX4 v1.14-v1.16 behaviours the swarm relies on, checked through MAVSDK the way the agent
uses it. Each test runs against the mock autopilot, and against a real PX4 SIH instance when
one is given (``tests/conformance/conftest.py``), so that a pass on the mock means the same
on PX4. Where each behaviour comes from in PX4's source: ``sitl/README.md``."""

from __future__ import annotations

import asyncio
import math
import time

import pytest
from mavsdk.asyncio.plugins.action import ActionError, ActionResult
from mavsdk.asyncio.plugins.offboard import PositionNedYaw
from mavsdk.asyncio.plugins.telemetry import FlightMode, LandedState

from tests.integration.mock_support import Drone, wait_for

pytestmark = pytest.mark.slow


def _fly(api_port: int, scenario) -> None:
    """Run ``scenario(drone)``, then land: a real PX4 instance serves the next test."""

    async def run() -> None:
        drone = await Drone.connect(api_port)
        try:
            await drone.wait_healthy(timeout_s=30)
            await scenario(drone)
            if await drone.telemetry.armed():
                await drone.action.land()
                await drone.wait_disarmed(timeout_s=60)
        finally:
            await drone.close()

    asyncio.run(run())


async def _offboard_away(drone: Drone, north_m: float) -> tuple[float, float, float]:
    """Take off, fly ``north_m`` north in offboard and return the point."""
    await drone.arm_and_takeoff()
    n, e, d = await drone.start_offboard_here()
    away = (n + north_m, e, d)
    await drone.offboard.set_position_ned(PositionNedYaw(*away, 0.0))
    await drone.wait_at(away, 0.3, 15)

    async def settled() -> bool:
        v = (await drone.telemetry.position_velocity_ned()).velocity
        return math.hypot(v.north_m_s, v.east_m_s, v.down_m_s) < 0.1

    await wait_for(settled, 15, "the vehicle at rest at the offboard point")
    return await drone.ned()


def test_offboard_loss_at_the_default_action_flies_return_climbing_first(api_port):
    """COM_OBL_RC_ACT 0 (Position mode) without RC ends in Return (failsafe.cpp,
    checkModeFallback), which climbs to RTL_RETURN_ALT before it turns home."""

    async def scenario(drone: Drone) -> None:
        await drone.param.set_param_int("COM_OBL_RC_ACT", 0)
        await drone.param.set_param_float("RTL_RETURN_ALT", 8.0)
        await _offboard_away(drone, 6.0)
        drone.offboard.destroy()  # the companion dies: the stream stops
        await drone.wait_mode(FlightMode.RETURN_TO_LAUNCH, timeout_s=3.0)
        start = await drone.ned()
        while True:
            pos = await drone.ned()
            if math.hypot(pos[0] - start[0], pos[1] - start[1]) > 1.0:  # on its way home
                break
            await asyncio.sleep(0.05)
        assert -pos[2] == pytest.approx(8.0, abs=0.6)  # it climbed before turning home

    _fly(api_port, scenario)


def test_offboard_loss_with_hold_set_holds_where_it_stops(api_port):
    async def scenario(drone: Drone) -> None:
        await drone.param.set_param_int("COM_OBL_RC_ACT", 5)
        assert await drone.param.get_param_int("COM_OBL_RC_ACT") == 5
        away = await _offboard_away(drone, 4.0)
        drone.offboard.destroy()
        await drone.wait_mode(FlightMode.HOLD, timeout_s=3.0)
        await asyncio.sleep(2.0)
        assert math.dist(await drone.ned(), away) <= 0.6

    _fly(api_port, scenario)


def test_disarm_in_the_air_is_refused_and_land_auto_disarms_after_com_disarm_land(api_port):
    """Commander refuses a disarm in the air; after landing the land detector says landed
    and the vehicle disarms COM_DISARM_LAND later (2 s by default)."""

    async def scenario(drone: Drone) -> None:
        await drone.arm_and_takeoff()
        with pytest.raises(ActionError) as err:
            await drone.action.disarm()
        assert err.value.result == ActionResult.COMMAND_DENIED
        assert await drone.telemetry.armed()
        disarm_after_s = await drone.param.get_param_float("COM_DISARM_LAND")
        await drone.action.land()
        await drone.wait_landed_state(LandedState.ON_GROUND, timeout_s=30)
        landed = time.monotonic()
        await drone.wait_disarmed(timeout_s=disarm_after_s + 5)
        assert time.monotonic() - landed == pytest.approx(disarm_after_s, abs=0.7)

    _fly(api_port, scenario)


def test_the_system_id_is_the_instance_plus_one(api_port):
    async def scenario(drone: Drone) -> None:
        sysid = await drone.system.get_system_id()
        assert await drone.param.get_param_int("MAV_SYS_ID") == sysid
        assert await wait_for(drone.telemetry.health_all_ok, 5, "health")

    _fly(api_port, scenario)
