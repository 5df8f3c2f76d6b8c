"""MAVSDK flies the mock like PX4 SITL: takeoff, an offboard square, hold, land, disarm;
offboard refusal without setpoints and the offboard-loss failsafe (Return at PX4's default:
``tests/conformance``)."""

from __future__ import annotations

import asyncio
import math
import time

import pytest
from mavsdk.asyncio.plugins.offboard import OffboardError, OffboardResult, PositionNedYaw
from mavsdk.asyncio.plugins.telemetry import FlightMode, LandedState
from pymavlink.dialects.v20 import common as mav

from sitl.gcs_link import GcsLink
from sitl.mock_autopilot.px4_modes import OFFBOARD
from tests.integration.conftest import mock_args
from tests.integration.mock_support import Drone, wait_for

pytestmark = pytest.mark.slow


def test_takeoff_offboard_square_hold_land_disarm(start_mock, ports):
    mock = start_mock(*mock_args(ports, 1, "--no-truth", "--gps-fix-delay", "0.5"))

    async def scenario() -> None:
        drone = await Drone.connect(ports["base"])
        try:
            await drone.wait_healthy()
            health = await drone.telemetry.health()
            assert health.is_armable and health.is_global_position_ok and health.is_home_position_ok

            alt = await drone.arm_and_takeoff()
            d = (await drone.ned())[2]
            assert abs(-d - alt) <= 0.5

            await drone.start_offboard_here()
            corners, reached = await drone.fly_square(4.0, tol_m=0.5)
            for corner, pos in zip(corners, reached, strict=True):
                assert math.dist(corner, pos) <= 0.5

            await drone.offboard.stop()
            await drone.wait_mode(FlightMode.HOLD)
            hold = await drone.ned()
            assert math.dist(hold, corners[-1]) <= 0.8  # Hold brakes from where it was

            await drone.action.land()
            await drone.wait_mode(FlightMode.LAND)
            await drone.wait_landed_state(LandedState.ON_GROUND, timeout_s=15)
            await drone.wait_disarmed(timeout_s=5)
            assert -(await drone.ned())[2] < 0.05
            assert drone.status.find("disarm") is not None
        finally:
            await drone.close()

    asyncio.run(scenario())
    assert mock.stop() == 0


def test_offboard_refused_without_setpoints_and_loss_failsafe(start_mock, ports):
    mock = start_mock(*mock_args(ports, 1, "--no-truth", "--gps-fix-delay", "0.5"))
    gcs = GcsLink(ports["gcs"])

    async def scenario() -> None:
        drone = await Drone.connect(ports["base"])
        try:
            await drone.wait_healthy()
            # MAVSDK itself refuses to start offboard before a setpoint is set ...
            with pytest.raises(OffboardError) as err:
                await drone.offboard.start()
            assert err.value.result == OffboardResult.NO_SETPOINT_SET
            # ... and the autopilot refuses the mode switch while no setpoints arrive.
            gcs.wait_vehicle(1)
            ack = gcs.command(1, mav.MAV_CMD_DO_SET_MODE, 1, OFFBOARD.main, OFFBOARD.sub)
            assert ack.result == mav.MAV_RESULT_TEMPORARILY_REJECTED
            await wait_for(lambda: drone.status.find("Offboard denied"), 3, "denial STATUSTEXT")

            await drone.param.set_param_int("COM_OBL_RC_ACT", 5)  # Hold, as the agent sets it
            await drone.arm_and_takeoff()
            loss_t = await drone.param.get_param_float("COM_OF_LOSS_T")
            n, e, d = await drone.start_offboard_here()
            await drone.offboard.set_position_ned(PositionNedYaw(n + 2.0, e, d, 0.0))
            await drone.wait_at((n + 2.0, e, d), 0.3, 10)

            # Stop the setpoint stream without leaving offboard (as a crashed companion would).
            drone.offboard.destroy()
            stopped = time.monotonic()
            found = await wait_for(
                lambda: drone.status.find("no offboard signal", since=stopped),
                loss_t + 0.5,
                "offboard-loss STATUSTEXT",
            )
            assert found[0] - stopped <= loss_t + 0.5
            assert "Hold" in found[1]
            await drone.wait_mode(FlightMode.HOLD, timeout_s=2.0)
            held = await drone.ned()
            assert math.dist(held, (n + 2.0, e, d)) <= 0.5
        finally:
            await drone.close()

    try:
        asyncio.run(scenario())
    finally:
        gcs.close()
    assert mock.stop() == 0
