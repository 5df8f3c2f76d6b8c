"""Arming checks, unsupported commands, parameters that change behaviour, failure injection."""

from __future__ import annotations

import asyncio

import pytest
from mavsdk.asyncio.plugins.action import ActionError, ActionResult
from mavsdk.asyncio.plugins.failure import (
    FailureAsync,
    FailureError,
    FailureResult,
    FailureType,
    FailureUnit,
)
from mavsdk.asyncio.plugins.offboard import PositionNedYaw
from pymavlink.dialects.v20 import common as mav

from sitl.gcs_link import GcsLink
from tests.integration.conftest import mock_args
from tests.integration.mock_support import Drone, wait_for

pytestmark = pytest.mark.slow


async def _max_speed_to(drone: Drone, target: tuple[float, float, float], timeout_s: float):
    """Fly offboard to ``target``; the largest horizontal speed seen on the way."""
    await drone.offboard.set_position_ned(PositionNedYaw(*target, 0.0))
    top = 0.0

    async def probe():
        nonlocal top
        vel = await drone.telemetry.velocity_ned()
        top = max(top, (vel.north_m_s**2 + vel.east_m_s**2) ** 0.5)
        pos = await drone.ned()
        return sum((a - b) ** 2 for a, b in zip(pos, target, strict=True)) ** 0.5 < 0.5

    await wait_for(probe, timeout_s, f"arrival at {target}", poll_s=0.02)

    async def settled():
        vel = await drone.telemetry.velocity_ned()
        return (vel.north_m_s**2 + vel.east_m_s**2 + vel.down_m_s**2) ** 0.5 < 0.1

    await wait_for(settled, 10, f"coming to rest at {target}")
    return top


def test_arming_refused_unsupported_command_and_speed_limit_param(start_mock, ports):
    # A GPS fix only 8 s after boot: time to try arming while the vehicle is not ready.
    mock = start_mock(*mock_args(ports, 1, "--no-truth", "--gps-fix-delay", "8"))
    gcs = GcsLink(ports["gcs"])

    async def scenario() -> None:
        drone = await Drone.connect(ports["base"])
        try:
            health = await drone.telemetry.health()
            assert not health.is_armable and not health.is_global_position_ok
            with pytest.raises(ActionError) as err:
                await drone.action.arm()
            assert err.value.result == ActionResult.COMMAND_DENIED
            await wait_for(lambda: drone.status.find("Arming denied"), 3, "arming STATUSTEXT")
            assert not await drone.telemetry.armed()

            # Commands the autopilot does not implement are acked UNSUPPORTED.
            with pytest.raises(ActionError) as err:
                await drone.action.reboot()
            assert err.value.result == ActionResult.UNSUPPORTED
            gcs.wait_vehicle(1)
            assert gcs.command(1, 31010, 1.0).result == mav.MAV_RESULT_UNSUPPORTED

            await drone.wait_healthy(timeout_s=15)
            await drone.arm_and_takeoff()
            n, e, d = await drone.start_offboard_here()

            fast = await _max_speed_to(drone, (n + 12.0, e, d), 20)
            await drone.param.set_param_float("MPC_XY_VEL_MAX", 2.0)
            assert await drone.param.get_param_float("MPC_XY_VEL_MAX") == pytest.approx(2.0)
            capped = await _max_speed_to(drone, (n, e, d), 30)
            assert fast > 4.0, f"default MPC_XY_VEL_MAX should allow > 4 m/s, saw {fast:.2f}"
            # In offboard PX4's velocity PID overshoots its clamped setpoint a little.
            assert 1.7 <= capped <= 2.3, f"MPC_XY_VEL_MAX=2 should cap the speed: {capped:.2f}"
        finally:
            await drone.close()

    try:
        asyncio.run(scenario())
    finally:
        gcs.close()
    assert mock.stop() == 0


def test_gps_failure_injection_reported_in_health(start_mock, ports):
    mock = start_mock(*mock_args(ports, 1, "--no-truth", "--gps-fix-delay", "0.5"))
    gcs = GcsLink(ports["gcs"])

    async def scenario() -> None:
        drone = await Drone.connect(ports["base"])
        try:
            await drone.wait_healthy()
            # SYS_FAILURE_EN=0: MAVSDK refuses, and so does the autopilot when asked directly.
            with pytest.raises(FailureError) as err:
                await drone.failure.inject(FailureUnit.SENSOR_GPS, FailureType.OFF, 0)
            assert err.value.result == FailureResult.DISABLED
            gcs.wait_vehicle(1)
            ack = gcs.command(1, mav.MAV_CMD_INJECT_FAILURE, mav.FAILURE_UNIT_SENSOR_GPS, 1, 0)
            assert ack.result == mav.MAV_RESULT_DENIED
            assert (await drone.telemetry.health()).is_global_position_ok

            await drone.param.set_param_int("SYS_FAILURE_EN", 1)
            assert await drone.param.get_param_int("SYS_FAILURE_EN") == 1
            # MAVSDK's failure plugin reads SYS_FAILURE_EN when it is enabled and does not
            # follow later changes, so a new plugin instance is needed (as with PX4 SITL).
            drone.failure.destroy()
            drone.failure = FailureAsync(drone.system)
            await drone.failure.inject(FailureUnit.SENSOR_GPS, FailureType.OFF, 0)

            async def gps_bad():
                h = await drone.telemetry.health()
                return (
                    not h.is_global_position_ok and not h.is_armable and not h.is_local_position_ok
                )

            await wait_for(gps_bad, 3, "health reporting the GPS failure")
            assert not await drone.telemetry.health_all_ok()
            assert (await drone.telemetry.gps_info()).num_satellites == 0
            with pytest.raises(ActionError):
                await drone.action.arm()

            await drone.failure.inject(FailureUnit.SENSOR_GPS, FailureType.OK, 0)
            await drone.wait_healthy(timeout_s=5)
        finally:
            await drone.close()

    try:
        asyncio.run(scenario())
    finally:
        gcs.close()
    assert mock.stop() == 0
