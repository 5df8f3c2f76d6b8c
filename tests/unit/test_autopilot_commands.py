"""Commands to the autopilot over a lossy link. The agent arms only once the autopilot
reports its pre-arm checks passed (PX4's ``MAV_SYS_STATUS_PREARM_CHECK``, MAVSDK's
``is_armable``): without RC, PX4 arms only after it has heard a ground station, and the first
heartbeats can be lost. A mode command that times out is sent again; a refused one is not."""

from __future__ import annotations

import asyncio
from types import SimpleNamespace

import numpy as np
import pytest
from mavsdk.plugins.action.action import ActionError, ActionResult

from flightsw.autopilot import SETUP_ATTEMPTS, AutopilotError, MavsdkAutopilot, Telemetry


class FakeTelemetry:
    """MAVSDK's health stream: not armable for ``not_armable`` reports (0.05 s apart), then
    armable; ``None``: never."""

    def __init__(self, calls: list[str], not_armable: int | None) -> None:
        self.calls, self.not_armable = calls, not_armable

    async def subscribe_health(self):
        n = 0
        while True:
            armable = self.not_armable is not None and n >= self.not_armable
            self.calls.append(f"health armable={armable}")
            yield SimpleNamespace(is_armable=armable)
            n += 1
            await asyncio.sleep(0.05)


class FakeAction:
    """MAVSDK's action plugin; ``land`` fails with ``land_results`` first, then succeeds."""

    def __init__(self, calls: list[str], land_results: list[ActionResult] = ()) -> None:
        self.calls, self.land_results = calls, list(land_results)

    async def land(self) -> None:
        self.calls.append("land")
        if self.land_results:
            raise ActionError(self.land_results.pop(0), "land()")

    async def set_takeoff_altitude(self, altitude_m: float) -> None:
        self.calls.append("altitude")

    async def arm(self) -> None:
        self.calls.append("arm")

    async def takeoff(self) -> None:
        self.calls.append("takeoff")


def _autopilot(not_armable: int | None) -> tuple[MavsdkAutopilot, list[str]]:
    calls: list[str] = []
    ap = MavsdkAutopilot("udpin://127.0.0.1:0")
    ap.frame = SimpleNamespace(home_in_swarm_ned_m=np.zeros(3))
    ap._telemetry, ap._action = FakeTelemetry(calls, not_armable), FakeAction(calls)
    # Already at the take-off altitude: take_off returns once it has armed and taken off.
    ap._latest = Telemetry(np.array([0.0, 0.0, -10.0]), np.zeros(3), 0.0)
    return ap, calls


def test_take_off_waits_for_the_pre_arm_checks_before_arming():
    ap, calls = _autopilot(not_armable=3)
    asyncio.run(ap.take_off(10.0, timeout_s=5.0))
    assert calls == [
        "health armable=False", "health armable=False", "health armable=False",
        "health armable=True", "altitude", "arm", "takeoff",
    ]  # fmt: skip


def test_an_autopilot_that_never_becomes_armable_is_a_clear_error_and_is_not_armed():
    ap, calls = _autopilot(not_armable=None)
    with pytest.raises(AutopilotError, match=r"not ready to arm within 0\.3 s: its pre-arm checks"):
        asyncio.run(ap.take_off(10.0, timeout_s=0.3))
    assert "arm" not in calls


def test_a_land_that_times_out_is_sent_again():
    calls: list[str] = []
    ap = MavsdkAutopilot("udpin://127.0.0.1:0")
    ap._action = FakeAction(calls, [ActionResult.TIMEOUT, ActionResult.TIMEOUT])
    asyncio.run(ap.land())
    assert calls == ["land", "land", "land"]


def test_a_land_that_never_gets_through_is_a_clear_error_after_every_attempt():
    calls: list[str] = []
    ap = MavsdkAutopilot("udpin://127.0.0.1:0")
    ap._action = FakeAction(calls, [ActionResult.TIMEOUT] * SETUP_ATTEMPTS)
    with pytest.raises(AutopilotError, match="autopilot did not land: TIMEOUT"):
        asyncio.run(ap.land())
    assert calls == ["land"] * SETUP_ATTEMPTS


def test_a_refused_land_is_not_sent_again():
    calls: list[str] = []
    ap = MavsdkAutopilot("udpin://127.0.0.1:0")
    ap._action = FakeAction(calls, [ActionResult.COMMAND_DENIED])
    with pytest.raises(AutopilotError, match="COMMAND_DENIED"):
        asyncio.run(ap.land())
    assert calls == ["land"]


def test_a_port_another_program_holds_is_a_clear_autopilot_error():
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as held:
        held.bind(("0.0.0.0", 0))
        url = f"udpin://0.0.0.0:{held.getsockname()[1]}"
        with pytest.raises(AutopilotError, match=f"could not open {url}: .*BIND_ERROR"):
            asyncio.run(MavsdkAutopilot(url, 1).connect(1.0))
