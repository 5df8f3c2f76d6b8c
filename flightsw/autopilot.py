"""The link to the vehicle's autopilot: MAVSDK 4 (``mavsdk.asyncio``), in the swarm frame.

Everything MAVSDK-specific stays in this file: connecting, waiting for health, arming,
taking off, the offboard stream and the mode commands. Positions go in and come out in the
swarm frame; the conversion to the vehicle's own local frame uses its home position
(:mod:`flightsw.frames`). Telemetry arrives by subscription and is cached, so the control
loop reads the latest sample without waiting on the autopilot.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from flightsw.adsb import AdsbReport
from flightsw.errors import RuntimeFailure
from flightsw.frames import VehicleFrame

log = logging.getLogger(__name__)

SETUP_ATTEMPTS = 5
"""Tries of each set-up request (a parameter, the take-off altitude, arm, take-off) and
mode command (hold, land, return) before the agent gives up: MAVSDK resends a command a
few times itself, but over a lossy radio a parameter set can still time out. A refusal
(``COMMAND_DENIED``) is not tried again."""


ATTEMPT_TIMEOUT_S = 5.0
"""How long one attempt of a set-up request or mode command may take."""


def _why(exc: BaseException) -> str:
    """A failed request's reason: MAVSDK's result, or the attempts that went unanswered."""
    return str(exc) or f"no answer within {ATTEMPT_TIMEOUT_S:g} s, {SETUP_ATTEMPTS} times"


OFFBOARD_PRIMING_SETPOINTS = 5
"""Setpoints streamed (20 Hz) before asking for offboard."""


async def _attempts(what: str, call: Callable[..., Awaitable[Any]], *args: Any) -> Any:
    """``await call(*args)`` (at most :data:`ATTEMPT_TIMEOUT_S` each), tried up to
    :data:`SETUP_ATTEMPTS` times while it times out or fails on the link; the last failure
    is raised as it came."""
    from mavsdk.exceptions import MavsdkError

    for attempt in range(1, SETUP_ATTEMPTS + 1):
        try:
            return await asyncio.wait_for(call(*args), ATTEMPT_TIMEOUT_S)
        except (MavsdkError, TimeoutError) as exc:
            result = getattr(getattr(exc, "result", None), "name", "")
            if attempt == SETUP_ATTEMPTS or "DENIED" in str(result):
                raise
            log.warning("%s failed (%s), attempt %d of %d: trying again",
                        what, result or type(exc).__name__, attempt, SETUP_ATTEMPTS)  # fmt: skip
    raise AssertionError("unreachable")


OFFBOARD_LOSS_PARAM = "COM_OBL_RC_ACT"
OFFBOARD_LOSS_VALUES = {"return": 3, "land": 4, "hold": 5}
"""PX4's ``COM_OBL_RC_ACT`` values (``commander/commander_params.c``) for the swarm's
offboard-loss actions."""


class AutopilotError(RuntimeFailure):
    """The autopilot is absent, unhealthy or refused a command: the agent cannot fly."""


@dataclass(frozen=True)
class Telemetry:
    """The latest own state, swarm frame."""

    pos_ned_m: np.ndarray
    vel_ned_m_s: np.ndarray
    received_s: float
    """Monotonic time the sample arrived."""


class Autopilot(Protocol):
    """What the agent runtime needs from an autopilot."""

    async def connect(self, timeout_s: float) -> None: ...

    async def prepare(self, origin_lla: tuple[float, float, float], timeout_s: float) -> None: ...

    async def apply_limits(self, max_speed_m_s: float, max_accel_m_s2: float) -> None: ...

    async def set_offboard_loss(self, action: str) -> None: ...

    async def take_off(self, altitude_m: float, timeout_s: float) -> None: ...

    async def start_offboard(self, timeout_s: float) -> None: ...

    async def send_setpoint(
        self,
        pos_ned_m: np.ndarray,
        vel_ned_m_s: np.ndarray,
        yaw_rad: float,
        acc_ned_m_s2: np.ndarray | None = None,
    ) -> None: ...

    def telemetry(self) -> Telemetry | None: ...

    def armed(self) -> bool | None:
        """Whether the autopilot last reported itself armed (None: not yet reported)."""
        ...

    def flight_mode(self) -> tuple[str, float] | None:
        """The autopilot's flight mode as MAVSDK names it (``OFFBOARD``, ``HOLD``, ``LAND``,
        ``RETURN_TO_LAUNCH``, ...) and the monotonic time it was first reported; None until
        one is."""
        ...

    async def follow_traffic(self) -> None: ...

    def traffic(self) -> list[AdsbReport]: ...

    async def hold(self) -> None: ...

    async def land(self) -> None: ...

    async def return_to_launch(self) -> None: ...

    async def wait_landed(self, timeout_s: float) -> bool: ...

    async def close(self) -> None: ...


def _route_mavsdk_logs() -> None:
    """Send MAVSDK's own log lines through :mod:`logging` (logger ``mavsdk``), where the
    agent's log format and level apply, instead of raw to stderr."""
    from mavsdk.logging import LogLevel, log_subscribe

    mavsdk_log = logging.getLogger("mavsdk")
    levels = {
        LogLevel.DEBUG: logging.DEBUG,
        LogLevel.INFO: logging.INFO,
        LogLevel.WARN: logging.WARNING,
        LogLevel.ERROR: logging.ERROR,
    }

    def forward(level, message: str, _file, _line) -> bool:
        mavsdk_log.log(levels.get(level, logging.INFO), "%s", message)
        return True

    log_subscribe(forward)


class MavsdkAutopilot:
    """One PX4 vehicle through MAVSDK 4 (native binding, no mavsdk_server)."""

    def __init__(self, url: str, system_id: int | None = None) -> None:
        self.url = url
        self.system_id = system_id
        """The vehicle's MAVLink system id (PX4's ``MAV_SYS_ID``): where several vehicles
        share a port, the one to fly; None takes the first autopilot that answers."""
        self.frame: VehicleFrame | None = None
        # mavsdk.asyncio's Mavsdk and System once connected (the binding has no type hints).
        self._mavsdk: Any = None
        self._system: Any = None
        self._plugins: list = []
        self._tasks: list[asyncio.Task] = []
        self._latest: Telemetry | None = None
        self._in_air = False
        self._armed: bool | None = None
        self._mode: tuple[str, float] | None = None
        self._traffic: list[AdsbReport] = []

    async def connect(self, timeout_s: float) -> None:
        """Find the autopilot on ``url``; raise :class:`AutopilotError` if none answers."""
        from mavsdk.asyncio import Configuration, Mavsdk
        from mavsdk.asyncio.component_type import ComponentType

        _route_mavsdk_logs()
        cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        self._mavsdk = Mavsdk(cfg)
        from mavsdk.exceptions import MavsdkError

        try:
            await self._mavsdk.add_any_connection(self.url)
        except MavsdkError as exc:  # e.g. the port is another program's
            raise AutopilotError(f"could not open {self.url}: {exc}") from None
        self._system = await self._find_system(timeout_s)
        from mavsdk.asyncio.plugins.action import ActionAsync
        from mavsdk.asyncio.plugins.offboard import OffboardAsync
        from mavsdk.asyncio.plugins.param import ParamAsync
        from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

        self._action = ActionAsync(self._system)
        self._offboard = OffboardAsync(self._system)
        self._telemetry = TelemetryAsync(self._system)
        self._param = ParamAsync(self._system)
        self._plugins = [self._offboard, self._action, self._telemetry, self._param]
        log.info("autopilot found on %s", self.url)

    async def _find_system(self, timeout_s: float):
        """The autopilot with :attr:`system_id` among those heard on the connection (PX4
        instances 9 and above share one port), or the first one if no id is asked for."""
        if self.system_id is None:
            system = await self._mavsdk.first_autopilot(timeout_s=timeout_s)
            if system is None:
                raise AutopilotError(
                    f"no autopilot answered on {self.url} within {timeout_s:g} s "
                    "(is PX4 SITL or `flightsw mock-autopilot` running on that port?)"
                )
            return system
        deadline = time.monotonic() + timeout_s
        seen: set[int] = set()
        while True:
            for system in await self._mavsdk.get_systems():
                if not await system.has_autopilot():
                    continue
                sysid = await system.get_system_id()
                if sysid == self.system_id:
                    if seen:
                        log.info("flying system %d; also heard %s here", sysid, sorted(seen))
                    return system
                seen.add(sysid)
            if time.monotonic() >= deadline:
                heard = f"; heard system(s) {sorted(seen)}" if seen else ""
                raise AutopilotError(
                    f"no autopilot with system id {self.system_id} answered on {self.url} "
                    f"within {timeout_s:g} s{heard} (is PX4 SITL or `flightsw mock-autopilot` "
                    "running, and MAV_SYS_ID the vehicle's id?)"
                )
            await asyncio.sleep(0.1)

    async def prepare(self, origin_lla: tuple[float, float, float], timeout_s: float) -> None:
        """Wait for a healthy autopilot with a home position; subscribe to telemetry."""
        deadline = time.monotonic() + timeout_s
        try:
            async with asyncio.timeout(timeout_s):
                async for ok in self._telemetry.subscribe_health_all_ok():
                    if ok:
                        break
                async for home in self._telemetry.subscribe_home():
                    if math.isfinite(home.latitude_deg) and math.isfinite(home.longitude_deg):
                        break
        except TimeoutError:
            health = await self._safe(self._telemetry.health())
            raise AutopilotError(
                f"autopilot on {self.url} not ready within {timeout_s:g} s "
                f"(health: {health}); check its pre-flight checks"
            ) from None
        self.frame = VehicleFrame.from_home(
            origin_lla, home.latitude_deg, home.longitude_deg, home.absolute_altitude_m
        )
        log.info(
            "home at %s m in the swarm frame (%.1f s to healthy)",
            np.round(self.frame.home_in_swarm_ned_m, 2).tolist(),
            timeout_s - (deadline - time.monotonic()),
        )
        self._tasks = [
            asyncio.create_task(self._follow_position(), name="telemetry"),
            asyncio.create_task(self._follow_flags(), name="flags"),
            asyncio.create_task(self._follow_mode(), name="mode"),
            asyncio.create_task(self._follow_armed(), name="armed"),
        ]
        with contextlib.suppress(Exception):
            await self._telemetry.set_rate_position_velocity_ned(50.0)

    async def _safe(self, awaitable):
        try:
            return await asyncio.wait_for(awaitable, 2.0)
        except Exception as exc:  # a diagnostic only: report what went wrong instead
            return f"unknown ({type(exc).__name__})"

    async def _follow_position(self) -> None:
        assert self.frame is not None
        async for pv in self._telemetry.subscribe_position_velocity_ned():
            p, v = pv.position, pv.velocity
            self._latest = Telemetry(
                pos_ned_m=self.frame.to_swarm(np.array([p.north_m, p.east_m, p.down_m])),
                vel_ned_m_s=np.array([v.north_m_s, v.east_m_s, v.down_m_s]),
                received_s=time.monotonic(),
            )

    async def _follow_flags(self) -> None:
        async for in_air in self._telemetry.subscribe_in_air():
            self._in_air = bool(in_air)

    async def _follow_mode(self) -> None:
        from mavsdk.plugins.telemetry import FlightMode

        async for mode in self._telemetry.subscribe_flight_mode():
            name = FlightMode(int(mode)).name
            if self._mode is None or self._mode[0] != name:
                self._mode = (name, time.monotonic())

    async def _follow_armed(self) -> None:
        async for armed in self._telemetry.subscribe_armed():
            self._armed = bool(armed)

    def telemetry(self) -> Telemetry | None:
        return self._latest

    def armed(self) -> bool | None:
        return self._armed

    def flight_mode(self) -> tuple[str, float] | None:
        return self._mode

    async def follow_traffic(self) -> None:
        """Collect what the autopilot's ADS-B receiver hears (ADSB_VEHICLE, MAVSDK's
        transponder plugin) for :meth:`traffic`."""
        from mavsdk.asyncio.plugins.transponder import TransponderAsync

        transponder = TransponderAsync(self._system)
        self._plugins.append(transponder)
        self._tasks.append(asyncio.create_task(self._follow_traffic(transponder), name="adsb"))
        log.info("following ADS-B traffic")

    async def _follow_traffic(self, transponder) -> None:
        async for v in transponder.subscribe_transponder():
            self._traffic.append(
                AdsbReport(
                    icao_address=int(v.icao_address),
                    lat_deg=float(v.latitude_deg),
                    lon_deg=float(v.longitude_deg),
                    alt_amsl_m=float(v.absolute_altitude_m),
                    heading_deg=float(v.heading_deg),
                    horizontal_speed_m_s=float(v.horizontal_velocity_m_s),
                    received_s=time.monotonic(),
                )
            )
            del self._traffic[:-64]  # a burst the loop has not taken yet: keep the newest

    def traffic(self) -> list[AdsbReport]:
        """The ADS-B reports received since the last call, oldest first."""
        out, self._traffic = self._traffic, []
        return out

    async def _await_telemetry(self, what: str, timeout_s: float, done) -> None:
        try:
            async with asyncio.timeout(timeout_s):
                while True:
                    t = self._latest
                    if t is not None and done(t):
                        return
                    await asyncio.sleep(0.05)  # telemetry arrives at 50 Hz; poll its cache
        except TimeoutError:
            raise AutopilotError(f"{what}: not done within {timeout_s:g} s") from None

    async def apply_limits(self, max_speed_m_s: float, max_accel_m_s2: float) -> None:
        """Make the autopilot's own limits the swarm's: PX4 flies a far position setpoint at
        up to ``MPC_XY_VEL_MAX`` (12 m/s by default), faster than the plans and the safety
        filter assume. Raises :class:`AutopilotError` if the autopilot refuses."""
        from mavsdk.asyncio.plugins.param import ParamError

        for name, value in (("MPC_XY_VEL_MAX", max_speed_m_s), ("MPC_ACC_HOR", max_accel_m_s2)):
            try:
                await _attempts(name, self._param.set_param_float, name, float(value))
            except (ParamError, TimeoutError) as exc:
                raise AutopilotError(
                    f"autopilot refused {name} = {value:g} ({exc}): the swarm's speed "
                    "limits would not hold; allow the parameter or change the scenario"
                ) from None
        log.info("MPC_XY_VEL_MAX = %g m/s, MPC_ACC_HOR = %g m/s^2", max_speed_m_s, max_accel_m_s2)

    async def set_offboard_loss(self, action: str) -> None:
        """Make ``action`` (``hold``, ``land``, ``return``; ``unchanged``: leave it) what the
        autopilot does when the setpoints stop (PX4's ``COM_OBL_RC_ACT``), and read it back.
        Raises :class:`AutopilotError` if the autopilot refuses or keeps another value: at
        PX4's default a vehicle whose agent dies flies Return through its swarm."""
        from mavsdk.asyncio.plugins.param import ParamError

        if action == "unchanged":
            value = await self._safe(self._param.get_param_int(OFFBOARD_LOSS_PARAM))
            log.warning(
                "%s left at %s: without RC, PX4's default (0) flies Return when the agent "
                "stops", OFFBOARD_LOSS_PARAM, value,
            )  # fmt: skip
            return
        want = OFFBOARD_LOSS_VALUES[action]
        try:
            name = OFFBOARD_LOSS_PARAM
            await _attempts(name, self._param.set_param_int, name, want)
            got = await _attempts(name, self._param.get_param_int, name)
        except (ParamError, TimeoutError) as exc:
            raise AutopilotError(
                f"autopilot refused {OFFBOARD_LOSS_PARAM} = {want} ({action}): {exc}; a "
                "vehicle whose agent stops would not do what the swarm expects"
            ) from None
        if got != want:
            raise AutopilotError(
                f"autopilot keeps {OFFBOARD_LOSS_PARAM} = {got} after setting {want} "
                f"({action}): a vehicle whose agent stops would not do what the swarm expects"
            )
        log.info("%s = %d: %s when the setpoints stop", OFFBOARD_LOSS_PARAM, want, action)

    async def take_off(self, altitude_m: float, timeout_s: float) -> None:
        """Arm and climb straight up to ``altitude_m`` above the swarm origin."""
        from mavsdk.asyncio.plugins.action import ActionError

        assert self.frame is not None
        above_home_m = altitude_m + float(self.frame.home_in_swarm_ned_m[2])
        await self._await_armable(timeout_s)
        try:
            await _attempts("take-off altitude", self._action.set_takeoff_altitude, above_home_m)
            await _attempts("arm", self._action.arm)
            await _attempts("take-off", self._action.takeoff)
        except (ActionError, TimeoutError) as exc:
            raise AutopilotError(f"autopilot refused to take off: {_why(exc)}") from None
        await self._await_telemetry(
            f"take-off to {altitude_m:g} m",
            timeout_s,
            lambda t: abs(-t.pos_ned_m[2] - altitude_m) <= 0.5,
        )

    async def _await_armable(self, timeout_s: float) -> None:
        """Wait until the autopilot reports its pre-arm checks passed (SYS_STATUS's
        ``MAV_SYS_STATUS_PREARM_CHECK``, MAVSDK's ``is_armable``; PX4 sets it from the
        checks for the current mode, ``mavlink/streams/SYS_STATUS.hpp``). Some checks pass
        only a while after the position is good: without RC, PX4 arms only once it has heard
        a ground station, and over a lossy link the first heartbeats can be lost, so an
        arm sent at once is denied."""
        try:
            async with asyncio.timeout(timeout_s):
                async for health in self._telemetry.subscribe_health():
                    if health.is_armable:
                        return
        except TimeoutError:
            raise AutopilotError(
                f"autopilot on {self.url} not ready to arm within {timeout_s:g} s: its "
                "pre-arm checks fail (a ground station such as QGroundControl shows which)"
            ) from None

    async def start_offboard(self, timeout_s: float) -> None:
        """Stream setpoints where the vehicle is, then switch to offboard: PX4 accepts the
        switch only while it has an offboard signal (a setpoint within ``COM_OF_LOSS_T``),
        so over a lossy link one setpoint may not do; a denial is met with another stream,
        up to :data:`SETUP_ATTEMPTS` times."""
        from mavsdk.asyncio.plugins.offboard import OffboardError

        t = self._latest
        assert t is not None
        for attempt in range(1, SETUP_ATTEMPTS + 1):
            for _ in range(OFFBOARD_PRIMING_SETPOINTS):
                await self.send_setpoint(t.pos_ned_m, np.zeros(3), 0.0)
                await asyncio.sleep(0.05)
            try:
                async with asyncio.timeout(timeout_s):
                    await self._offboard.start()
                return
            except (OffboardError, TimeoutError) as exc:
                if attempt == SETUP_ATTEMPTS:
                    raise AutopilotError(f"autopilot refused offboard: {exc}") from None
                log.warning("offboard refused (%s), attempt %d of %d: streaming again",
                            exc, attempt, SETUP_ATTEMPTS)  # fmt: skip

    async def send_setpoint(
        self,
        pos_ned_m: np.ndarray,
        vel_ned_m_s: np.ndarray,
        yaw_rad: float,
        acc_ned_m_s2: np.ndarray | None = None,
    ) -> None:
        """Position and velocity setpoints in the swarm frame, and an acceleration that PX4's
        velocity loop takes as feed-forward."""
        from mavsdk.asyncio.plugins.offboard import (
            AccelerationNed,
            PositionNedYaw,
            VelocityNedYaw,
        )

        assert self.frame is not None
        n, e, d = self.frame.to_local(pos_ned_m).tolist()
        vn, ve, vd = np.asarray(vel_ned_m_s, float).tolist()
        yaw_deg = math.degrees(yaw_rad)
        position, velocity = PositionNedYaw(n, e, d, yaw_deg), VelocityNedYaw(vn, ve, vd, yaw_deg)
        # MAVSDK's async wrapper runs every call on the default thread pool; a setpoint only
        # queues a MAVLink message (MAVSDK repeats it at 20 Hz by itself), so it is sent from
        # the control loop's thread without the two thread hand-offs.
        direct = getattr(self._offboard, "_plugin", None)
        target = self._offboard if direct is None else direct
        if acc_ned_m_s2 is None:
            call = target.set_position_velocity_ned(position, velocity)
        else:
            an, ae, ad = np.asarray(acc_ned_m_s2, float).tolist()
            acceleration = AccelerationNed(an, ae, ad)
            call = target.set_position_velocity_acceleration_ned(position, velocity, acceleration)
        if direct is None:
            await call

    async def hold(self) -> None:
        await self._command("hold", self._action.hold)

    async def land(self) -> None:
        await self._command("land", self._action.land)

    async def return_to_launch(self) -> None:
        await self._command("return", self._action.return_to_launch)

    async def _command(self, what: str, call: Callable[[], Awaitable[Any]]) -> None:
        """A mode command, tried as the set-up requests are: over a lossy link one land
        can time out, and a vehicle whose agent gave up on it would hover where the
        setpoints stopped."""
        from mavsdk.exceptions import MavsdkError

        try:
            await _attempts(what, call)
        except (MavsdkError, TimeoutError) as exc:
            raise AutopilotError(f"autopilot did not {what}: {_why(exc)}") from None

    async def wait_landed(self, timeout_s: float) -> bool:
        try:
            async with asyncio.timeout(timeout_s):
                async for armed in self._telemetry.subscribe_armed():
                    if not armed:
                        return True
        except TimeoutError:
            return False
        return False

    async def close(self) -> None:
        for task in self._tasks:
            task.cancel()
        for task in self._tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
        for plugin in self._plugins:
            plugin.destroy()
        if self._mavsdk is not None:
            self._mavsdk.destroy()
