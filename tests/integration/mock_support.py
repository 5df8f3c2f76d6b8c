"""Helpers of the mock autopilot tests: a MAVSDK-flown drone, a raw MAVLink ground station,
and waiting on conditions under a timeout (no sleeps standing in for events)."""

from __future__ import annotations

import asyncio
import contextlib
import inspect
import math
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field

from mavsdk.asyncio import Configuration, Mavsdk
from mavsdk.asyncio.component_type import ComponentType
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.failure import FailureAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync, PositionNedYaw
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import FlightMode, LandedState, TelemetryAsync


async def wait_for(
    probe: Callable[[], Awaitable[object] | object],
    timeout_s: float,
    what: str,
    poll_s: float = 0.05,
) -> object:
    """Call (and await) ``probe()`` until it is truthy; fail after ``timeout_s``."""
    end = time.monotonic() + timeout_s
    last = None
    while time.monotonic() < end:
        last = probe()
        if inspect.isawaitable(last):
            last = await last
        if last:
            return last
        await asyncio.sleep(poll_s)  # polling interval, not a stand-in for an event
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what} (last: {last!r})")


@dataclass
class StatusLog:
    """STATUSTEXTs received by a drone, with their arrival times."""

    entries: list[tuple[float, str]] = field(default_factory=list)

    def since(self, t: float) -> list[tuple[float, str]]:
        return [(ts, text) for ts, text in self.entries if ts >= t]

    def find(self, fragment: str, since: float = 0.0) -> tuple[float, str] | None:
        for ts, text in self.since(since):
            if fragment.lower() in text.lower():
                return ts, text
        return None


class Drone:
    """One MAVSDK instance connected to one vehicle, with the plugins the tests use."""

    def __init__(self, mavsdk: Mavsdk, system, port: int) -> None:
        self.mavsdk = mavsdk
        self.system = system
        self.port = port
        self.action = ActionAsync(system)
        self.telemetry = TelemetryAsync(system)
        self.offboard = OffboardAsync(system)
        self.param = ParamAsync(system)
        self.failure = FailureAsync(system)
        self.status = StatusLog()
        self._status_task = asyncio.create_task(self._collect_status())

    @classmethod
    async def connect(cls, port: int, timeout_s: float = 15.0) -> Drone:
        cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        mavsdk = Mavsdk(cfg)
        await mavsdk.add_any_connection(f"udpin://0.0.0.0:{port}")
        system = await mavsdk.first_autopilot(timeout_s=timeout_s)
        if system is None:
            mavsdk.destroy()
            raise AssertionError(f"no autopilot on udp port {port} within {timeout_s} s")
        return cls(mavsdk, system, port)

    async def _collect_status(self) -> None:
        async for st in self.telemetry.subscribe_status_text():
            self.status.entries.append((time.monotonic(), st.text))

    async def close(self) -> None:
        self._status_task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await self._status_task
        for plugin in (self.offboard, self.failure, self.param, self.action, self.telemetry):
            plugin.destroy()
        self.mavsdk.destroy()

    # ------------------------------------------------------------ waiting
    async def wait_healthy(self, timeout_s: float = 15.0) -> None:
        await wait_for(self.telemetry.health_all_ok, timeout_s, "health_all_ok")

    async def wait_mode(self, mode: FlightMode, timeout_s: float = 5.0) -> None:
        async def probe() -> bool:
            return await self.telemetry.flight_mode() == mode

        await wait_for(probe, timeout_s, f"flight mode {mode.name}")

    async def wait_landed_state(self, state: LandedState, timeout_s: float) -> None:
        async def probe() -> bool:
            return await self.telemetry.landed_state() == state

        await wait_for(probe, timeout_s, f"landed state {state.name}")

    async def wait_disarmed(self, timeout_s: float) -> None:
        async def probe() -> bool:
            return not await self.telemetry.armed()

        await wait_for(probe, timeout_s, "disarmed")

    async def ned(self) -> tuple[float, float, float]:
        p = (await self.telemetry.position_velocity_ned()).position
        return p.north_m, p.east_m, p.down_m

    async def wait_at(self, target: tuple[float, float, float], tol_m: float, timeout_s: float):
        async def probe():
            pos = await self.ned()
            return pos if math.dist(pos, target) <= tol_m else None

        return await wait_for(probe, timeout_s, f"position within {tol_m} m of {target}")

    # ------------------------------------------------------------- flying
    async def arm_and_takeoff(self, timeout_s: float = 20.0) -> float:
        """Arm, take off to MIS_TAKEOFF_ALT and wait in Hold; returns the altitude."""
        alt = await self.param.get_param_float("MIS_TAKEOFF_ALT")
        await self.action.arm()
        await self.action.takeoff()

        async def probe():
            pos = await self.ned()
            mode = await self.telemetry.flight_mode()
            return abs(-pos[2] - alt) <= 0.5 and mode == FlightMode.HOLD

        await wait_for(probe, timeout_s, f"takeoff to {alt} m and Hold")
        return alt

    async def start_offboard_here(self) -> tuple[float, float, float]:
        """Stream a setpoint at the current position, switch to Offboard, wait for the mode;
        returns that position (PX4's rule: a setpoint must flow before offboard starts)."""
        n, e, d = await self.ned()
        await self.offboard.set_position_ned(PositionNedYaw(n, e, d, 0.0))
        await self.offboard.start()
        await self.wait_mode(FlightMode.OFFBOARD)
        return n, e, d

    async def fly_square(self, side_m: float, tol_m: float = 0.5, timeout_s: float = 20.0):
        """Offboard position setpoints around a square from the current position."""
        n0, e0, d0 = await self.ned()
        corners = [
            (n0 + side_m, e0, d0),
            (n0 + side_m, e0 + side_m, d0),
            (n0, e0 + side_m, d0),
            (n0, e0, d0),
        ]
        reached = []
        for corner in corners:
            await self.offboard.set_position_ned(PositionNedYaw(*corner, 0.0))
            reached.append(await self.wait_at(corner, tol_m, timeout_s))
        return corners, reached
