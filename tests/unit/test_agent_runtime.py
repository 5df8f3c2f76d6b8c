"""The agent runtime's life cycle on virtual time: each flight here is minutes of mission
time and well under a second of wall time (fakes in ``runtime_fakes``)."""

from __future__ import annotations

import asyncio
from concurrent.futures import Future
from concurrent.futures.process import BrokenProcessPool

import numpy as np
import pytest

from flightsw.agent_runtime import AUTOPILOT_FAILSAFE_S, AUTOPILOT_SILENT_S
from flightsw.autopilot import AutopilotError, Telemetry
from flightsw.core.messages import StateMsg
from flightsw.core.planner import PlannerParams
from flightsw.planner_process import MAX_RESTARTS, PlannerProcess
from tests.unit.runtime_fakes import (
    EPOCH0_UNIX_S,
    FakeAutopilot,
    FakePlanner,
    Flight,
    now_s,
    run_virtual,
    wall_s,
)


def wall_s_at(t_s: float) -> float:
    """The fakes' wall clock at virtual time ``t_s``."""
    return EPOCH0_UNIX_S + t_s


def setpoint_gaps_s(autopilot: FakeAutopilot, after_s: float) -> list[tuple[float, float]]:
    """(start, length) of every gap between setpoints sent after ``after_s``."""
    times = np.array([t for t, _, _ in autopilot.setpoints if t >= after_s])
    gaps = np.diff(times)
    return [(float(times[i]), float(gaps[i])) for i in np.flatnonzero(gaps > 0.2)]


def test_hold_stops_the_setpoints_and_resume_restarts_offboard_where_it_holds():
    async def main():
        flight = Flight.make()
        task = await flight.fly_mission(lead_s=1.0)
        await asyncio.sleep(5.0)
        flight.bus.command("hold")
        await asyncio.sleep(4.0)
        held_at = flight.autopilot.pos_ned_m.copy()
        flight.bus.command("resume")
        await asyncio.sleep(4.0)
        flight.bus.command("land")
        return flight, await task, held_at

    flight, code, held_at = run_virtual(main)
    assert code == 0 and flight.runtime.stage == "landed"
    modes = [m for m in flight.autopilot.modes() if m in ("start_offboard", "hold", "land")]
    assert modes == ["start_offboard", "hold", "start_offboard", "land"]  # take-off, resume
    gaps = setpoint_gaps_s(flight.autopilot, after_s=0.0)
    assert len(gaps) == 1 and gaps[0][1] == pytest.approx(4.0, abs=0.1)  # no setpoint held
    # The first setpoint after resume starts where the vehicle holds, not where the
    # shaped reference would have been by then.
    t_resume = gaps[0][0] + gaps[0][1]
    first = next(p for t, p, _ in flight.autopilot.setpoints if t >= t_resume)
    assert np.linalg.norm(first[:2] - held_at[:2]) < 0.5
    assert flight.log.kinds().count("command") == 4


def test_a_start_outside_the_clock_window_is_refused_and_the_vehicle_keeps_holding():
    async def main():
        flight = Flight.make()
        task = asyncio.create_task(flight.runtime.run())
        await flight.airborne()
        flight.bus.command("start", epoch_unix_s=1e308)  # finite, absurd
        flight.bus.command("start", epoch_unix_s=wall_s() - 100.0)  # stale
        await asyncio.sleep(3.0)
        stage_after_refusals = flight.runtime.stage
        flight.bus.command("start", epoch_unix_s=wall_s() + 0.5)
        await flight.until(lambda: flight.runtime.stage == "mission")
        await asyncio.sleep(1.0)
        flight.bus.command("land")
        return flight, await task, stage_after_refusals

    flight, code, stage = run_virtual(main)
    assert stage == "airborne" and code == 0
    refused = [text for kind, text, _ in flight.log.events if kind == "start_refused"]
    assert len(refused) == 2 and all("are the clocks synchronised" in r for r in refused)
    assert flight.log.kinds().count("start") == 1 and flight.log.ticks


def test_a_clock_off_from_the_swarms_refuses_the_start_until_it_is_synchronised():
    async def main():
        flight = Flight.make()
        flight.bus.clock_offsets = {2: 5.0, 3: 5.1}  # this clock runs 5 s ahead of both
        task = asyncio.create_task(flight.runtime.run())
        await flight.airborne()
        flight.bus.command("start", epoch_unix_s=wall_s() + 0.5)
        await asyncio.sleep(3.0)
        stage_while_off = flight.runtime.stage
        flight.bus.clock_offsets = {2: 0.3, 3: 5.1}  # synchronised; vehicle 3 is the odd one
        flight.bus.command("start", epoch_unix_s=wall_s() + 0.5)
        await flight.until(lambda: flight.runtime.stage == "mission")
        flight.bus.command("land")
        return flight, await task, stage_while_off

    flight, code, stage = run_virtual(main)
    assert stage == "airborne" and code == 0
    refused = [text for kind, text, _ in flight.log.events if kind == "start_refused"]
    assert refused == [
        "this computer's clock is 5.0 s ahead of vehicle(s) 2, 3 (allowed 0.75 s; synchronise "
        "the clocks: NTP, GNSS time)"
    ]
    started = [f for kind, _, f in flight.log.events if kind == "start"]
    assert started == [
        {"epoch_unix_s": pytest.approx(started[0]["epoch_unix_s"]),
         "clock_ahead_of_peers_s": {"2": 0.3, "3": 5.1}}
    ]  # fmt: skip


def test_land_before_the_start_aborts_without_flying_the_mission():
    async def main():
        flight = Flight.make()
        task = asyncio.create_task(flight.runtime.run())
        await flight.airborne()
        flight.bus.command("land")
        return flight, await task

    flight, code = run_virtual(main)
    assert code == 0 and flight.runtime.stage == "landed"
    assert "land" in flight.autopilot.modes() and not flight.log.ticks
    assert "start" not in flight.log.kinds() and "landed" in flight.log.kinds()


def test_a_refused_take_off_fails_the_agent_with_the_reason_in_its_status_and_log():
    async def main():
        flight = Flight.make(autopilot=FakeAutopilot(refuse={"take_off"}))
        with pytest.raises(AutopilotError, match="refused take_off"):
            await flight.runtime.run()
        return flight

    flight = run_virtual(main)
    assert flight.runtime.stage == "failed"
    assert flight.bus.statuses[-1].stage == "failed"
    assert "refused take_off" in flight.bus.statuses[-1].detail
    assert ("error", "autopilot refused take_off", {}) in flight.log.events


def test_telemetry_lost_in_flight_stops_the_agent_as_a_runtime_failure():
    async def main():
        flight = Flight.make()
        task = await flight.fly_mission()
        await asyncio.sleep(2.0)
        flight.autopilot.telemetry_lost = True
        lost_at = now_s()
        with pytest.raises(AutopilotError, match="telemetry stopped"):
            await task
        return flight, lost_at

    flight, lost_at = run_virtual(main)
    assert flight.runtime.stage == "failed" and flight.bus.statuses[-1].stage == "failed"
    assert max(t for t, _, _ in flight.autopilot.setpoints) <= lost_at + 0.1
    assert "stopped" in flight.log.kinds()  # the loop statistics are written on the way out


class SilentAutopilot(FakeAutopilot):
    """Its telemetry stops arriving (the last sample stays), as when the link is cut or the
    autopilot restarts."""

    silent_from_s: float = float("inf")

    def telemetry(self) -> Telemetry | None:
        t = super().telemetry()
        assert t is not None
        return Telemetry(t.pos_ned_m, t.vel_ned_m_s, min(t.received_s, self.silent_from_s))


@pytest.mark.parametrize("how", ["restarted", "silent"])
def test_an_autopilot_that_restarts_or_falls_silent_in_flight_fails_the_agent(how):
    async def main():
        flight = Flight.make(autopilot=SilentAutopilot())
        task = await flight.fly_mission()
        await asyncio.sleep(2.0)
        gone_at = now_s()
        flight.autopilot.silent_from_s = gone_at
        if how == "restarted":
            flight.autopilot.mode = "disarmed"  # it booted again, on the ground
        with pytest.raises(AutopilotError) as err:
            await task
        return flight, gone_at, str(err.value)

    flight, gone_at, error = run_virtual(main)
    runtime = flight.runtime
    assert runtime.stage == "failed" and flight.bus.statuses[-1].detail == error
    last_setpoint_s = max(t for t, _, _ in flight.autopilot.setpoints)
    if how == "restarted":
        assert error == "the autopilot disarmed in flight: it restarted, or cut its motors"
        assert last_setpoint_s <= gone_at + 0.1
    else:
        assert error.startswith(f"no telemetry from the autopilot for {AUTOPILOT_SILENT_S:.0f}.")
        assert abs(last_setpoint_s - gone_at - AUTOPILOT_SILENT_S) <= 0.1  # a tick
    assert "stopped" in flight.log.kinds()


def test_a_dead_planner_is_logged_once_and_the_vehicle_flies_on():
    async def main():
        flight = Flight.make(planner=FakePlanner(failure="planner process lost 4 times"))
        task = await flight.fly_mission()
        await asyncio.sleep(3.0)
        flight.bus.command("land")
        return flight, await task

    flight, code = run_virtual(main)
    assert code == 0 and flight.log.kinds().count("planner_lost") == 1
    assert len(flight.log.ticks) >= 50  # 3 s at 20 Hz after the loss was seen


class BrokenPool:
    """A planner process that dies before every plan."""

    def submit(self, fn, *args):
        if fn.__name__ == "_warm_up":
            done: Future = Future()
            done.set_result(None)
            return done
        raise BrokenProcessPool("the planner process died")

    def shutdown(self, wait: bool = True, cancel_futures: bool = False) -> None:
        pass


def test_a_planner_process_that_dies_is_restarted_then_given_up():
    started = []

    def factory():
        started.append(1)
        return BrokenPool()

    planner = PlannerProcess(PlannerParams(), pool_factory=factory)
    planner.request(object())  # type: ignore[arg-type]  # never reaches the GA
    assert planner.failure is not None and "lost" in planner.failure
    assert planner.restarts == MAX_RESTARTS and len(started) == 1 + MAX_RESTARTS
    assert not planner.busy and planner.ready() is None
    planner.request(object())  # type: ignore[arg-type]
    assert len(started) == 1 + MAX_RESTARTS  # given up: no more processes


class FreezingAutopilot(FakeAutopilot):
    """Its agent's process is stopped for ``freeze_s`` at the first setpoint from ``at_s``
    on (the clock jumps, nothing runs); the vehicle meanwhile takes PX4's offboard-loss
    action (Hold) and stays where it was. Entering offboard again takes 0.8 s."""

    def __init__(self, at_s: float, freeze_s: float) -> None:
        super().__init__()
        self.at_s, self.freeze_s = at_s, freeze_s
        self.frozen_at: np.ndarray | None = None

    async def start_offboard(self, timeout_s: float) -> None:
        if self.frozen_at is not None:
            await asyncio.sleep(0.8)  # a lossy link: streamed setpoints, a second request
        await super().start_offboard(timeout_s)

    async def send_setpoint(self, pos_ned_m, vel_ned_m_s, yaw_rad, acc_ned_m_s2=None) -> None:
        await super().send_setpoint(pos_ned_m, vel_ned_m_s, yaw_rad, acc_ned_m_s2)
        if self.frozen_at is None and self.mode == "offboard" and now_s() >= self.at_s:
            self.frozen_at = self.pos_ned_m.copy()
            self.mode, self.vel_ned_m_s = "hold", np.zeros(3)
            asyncio.get_running_loop().virtual_s += self.freeze_s  # type: ignore[attr-defined]


def test_a_stopped_agent_resynchronises_from_where_the_vehicle_holds_without_stale_setpoints():
    async def main():
        flight = Flight.make(autopilot=FreezingAutopilot(at_s=15.0, freeze_s=5.0))
        task = await flight.fly_mission(lead_s=1.0)
        await asyncio.sleep(20.0)
        flight.bus.command("land")
        return flight, await task

    flight, code = run_virtual(main)
    autopilot = flight.autopilot
    assert code == 0 and autopilot.frozen_at is not None
    assert flight.runtime.stats.stalls == 1
    assert flight.log.kinds().count("resynchronised") == 1
    gaps = setpoint_gaps_s(autopilot, after_s=0.0)
    assert len(gaps) == 1 and gaps[0][1] == pytest.approx(5.8, abs=0.1)  # + entering offboard
    # Offboard is entered again, then the first setpoint starts where the vehicle holds: the
    # reference has moved on 10 m meanwhile, the shaper's last setpoint is 5 s old.
    t_resume = gaps[0][0] + gaps[0][1]
    restarts = [t for t, name in autopilot.calls if name == "start_offboard" and t >= t_resume]
    assert len(restarts) == 1
    first = next(p for t, p, _ in autopilot.setpoints if t >= t_resume)
    assert np.linalg.norm(first[:2] - autopilot.frozen_at[:2]) < 0.5
    assert autopilot.mode == "landed"


class FailsafeAutopilot(FakeAutopilot):
    """Loses its position estimate at ``at_s`` in offboard and takes PX4's failsafe: it leaves
    offboard for Land (PX4's Descend, which MAVLink reports as Land) and ignores setpoints."""

    def __init__(self, at_s: float) -> None:
        super().__init__()
        self.at_s = at_s
        self.failed_at_s: float | None = None

    async def send_setpoint(self, pos_ned_m, vel_ned_m_s, yaw_rad, acc_ned_m_s2=None) -> None:
        await super().send_setpoint(pos_ned_m, vel_ned_m_s, yaw_rad, acc_ned_m_s2)
        if self.failed_at_s is None and self.mode == "offboard" and now_s() >= self.at_s:
            self.failed_at_s = now_s()
            self.mode = "land"


def test_an_autopilot_failsafe_takes_the_vehicle_out_of_the_mission_and_is_reported():
    async def main():
        flight = Flight.make(autopilot=FailsafeAutopilot(at_s=15.0))
        task = await flight.fly_mission(lead_s=1.0)
        return flight, await asyncio.wait_for(task, 60.0)

    flight, code = run_virtual(main)
    autopilot, runtime = flight.autopilot, flight.runtime
    assert code == 0 and autopilot.failed_at_s is not None
    failsafe = [f for kind, _, f in flight.log.events if kind == "autopilot_failsafe"]
    assert failsafe == [{"mode": "LAND"}]
    # Seen within the confirmation time (and a tick): no setpoint and no command after it,
    # for PX4 flies its failsafe alone.
    seen_s = autopilot.failed_at_s + AUTOPILOT_FAILSAFE_S + 0.1
    assert autopilot.setpoints[-1][0] <= seen_s
    assert [name for t, name in autopilot.calls if t > autopilot.failed_at_s] == []
    # Its state stops (the peers time it out), its status says why, and it waits for the
    # landing to end.
    assert runtime.epoch_s is not None
    last_state_s = max(m.t_s for m in flight.bus.published if isinstance(m, StateMsg))
    assert last_state_s <= wall_s_at(seen_s) - runtime.epoch_s
    assert runtime.stage == "landed"
    assert flight.bus.statuses[-1].detail == "autopilot failsafe: LAND"
    assert flight.log.kinds()[-2:] == ["landed", "stopped"]
