"""The onboard agent: one vehicle's real-time shell around :func:`flightsw.core.agent.step`.

The runtime connects to the autopilot, takes off, switches to offboard and waits for the
ground station's ``start``, whose epoch makes mission time the same on every vehicle. Then,
at the scenario's control rate, each tick:

1. drains the peer bus (peers' states, detections and plans; own sensor returns; commands),
2. reads the latest own telemetry (already in the swarm frame),
3. takes a finished plan from the planner process, if there is one,
4. calls ``step`` and sends its setpoint (position + velocity feed-forward) to the autopilot,
5. publishes the state (at the state rate), plans and own detections to the peers,
6. hands a plan request, if any, to the planner process,
7. writes inputs, outputs and diagnostics to the flight log.

The planner (the GA, tens of milliseconds) runs in a separate process so that the setpoint
stream never waits for it; its plan enters ``step`` as an input of a later tick, which is why
a logged flight replays exactly. Everything the agent owns runs as tasks of one TaskGroup and
is cancelled and awaited on the way out: after a ``land``/``return`` command or arrival it
lands and exits; on SIGINT/SIGTERM it holds (or lands, if asked) and closes its log.
"""

from __future__ import annotations

import asyncio
import contextlib
import gc
import logging
import math
import signal
import time
from collections import Counter
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from typing import Literal, Protocol, cast

import numpy as np

from flightsw.adsb import ADSB_REPORT_PERIOD_S, adsb_detection
from flightsw.autopilot import Autopilot, AutopilotError, Telemetry
from flightsw.core.agent import (
    AgentState,
    Mission,
    Phase,
    StepInputs,
    StepOutputs,
    VehicleState,
    initial_state,
    step,
)
from flightsw.core.config import Scenario
from flightsw.core.messages import DetectionMsg, StateMsg
from flightsw.core.validate import check_own_detection
from flightsw.peer_bus import PeerBus
from flightsw.planner_process import Planner, PlannerProcess
from flightsw.setpoint_shaping import SetpointShaper
from flightsw.wire import (
    AgentStatusMsg,
    CommandMsg,
    Stage,
    clock_skew_problem,
    start_epoch_problem,
)

log = logging.getLogger(__name__)

StopAction = Literal["hold", "land"]


class FlightLog(Protocol):
    def tick(self, inputs: StepInputs, outputs: StepOutputs) -> None: ...

    def event(self, kind: str, text: str, **fields: object) -> None: ...

    def close(self) -> None: ...


@dataclass(frozen=True)
class AgentOptions:
    vehicle_id: int
    scenario: Scenario
    connect_timeout_s: float = 20.0
    ready_timeout_s: float = 30.0
    takeoff_timeout_s: float = 60.0
    on_stop: StopAction = "hold"
    """What the vehicle does when the agent is stopped by a signal."""
    status_period_s: float = 0.5
    clock: Callable[[], float] = time.time
    """Wall clock shared by the swarm (Unix seconds): mission time is ``clock() - epoch``."""
    monotonic: Callable[[], float] = time.monotonic
    """The loop's own clock (s): tick times, setpoint times, the age of telemetry and ADS-B
    reports (the autopilot stamps ``received_s`` on it)."""
    sleep: Callable[[float], Awaitable[None]] = asyncio.sleep
    """How the loop waits for its next tick (a test passes virtual time)."""


STALL_S = 0.5
"""A loop that did not run for this long (the process was stopped, or starved) has let the
setpoints lapse for half of PX4's default offboard-loss timeout (``COM_OF_LOSS_T``, 1 s,
``src/modules/commander/commander_params.c``): by the time it runs again the autopilot may
have taken its offboard-loss action, and the shaper's last setpoint is stale."""
AUTOPILOT_FAILSAFE_S = 2.0
"""A flight mode other than offboard, reported for this long and since at least this long
after the agent last entered offboard, is the autopilot's own doing: a failsafe (position
lost: ``src/modules/commander/failsafe/framework.cpp`` falls from the offboard-loss action to
Land and, without a position, to Descend, which MAVLink reports as Land) or a pilot. PX4
reports its mode in its 1 Hz HEARTBEAT, so a report from before a mode change can arrive
after it."""
FAILSAFE_STAGES: dict[str, Stage] = {"LAND": "landing", "RETURN_TO_LAUNCH": "returning"}
"""The stage an agent reports while its autopilot flies a failsafe (otherwise ``hold``)."""
AUTOPILOT_SILENT_S = 8.0
"""No telemetry for this long in flight: the autopilot (or its link) is gone, and the agent
gives up with an error, leaving the vehicle to PX4's offboard-loss failsafe. Longer than
:data:`AUTOPILOT_FAILSAFE_S` plus a few lost heartbeats, since PX4 stops its position stream
when it loses its estimate and takes a failsafe that the agent should report as such."""
STALE_TELEMETRY_S = 0.5
"""Own telemetry older than this is stale: the vehicle's state is not published (its peers
time it out rather than take an old position for a new one; PX4 stops sending its position
when its estimate is invalid)."""
FRESH_TELEMETRY_S = 0.2
"""After a stall the vehicle is re-synchronised only from telemetry at most this old."""

ADSB_MAX_AGE_S = 2.0 * ADSB_REPORT_PERIOD_S
"""An ADS-B report older than this when the loop takes it is dropped (heard before the
mission, or held up)."""


@dataclass
class LoopStats:
    """Timing of the control loop, for the flight log and the benchmarks."""

    setpoint_times_s: list[float] = field(default_factory=list)
    step_ms: list[float] = field(default_factory=list)
    late_ticks: int = 0
    stale_telemetry_ticks: int = 0
    stalls: int = 0
    """Times the loop did not run for :data:`STALL_S` or longer, and re-synchronised."""
    state_age_ms: list[float] = field(default_factory=list)
    """Age of each peer state when the loop used it: transport plus waiting for the tick."""
    planning_ticks: list[bool] = field(default_factory=list)
    """Per setpoint: was a plan being made (or a plan in force) at that moment."""
    own_detections_dropped: Counter = field(default_factory=Counter)
    """Own sensor returns (bus or ADS-B) that failed the checks, by reason."""
    wall_start_s: float = 0.0
    """When the loop started, on :attr:`AgentOptions.monotonic`."""
    cpu_start_s: float = field(default_factory=time.process_time)

    def summary(self, now_s: float) -> dict[str, float]:
        """Loop timing up to ``now_s`` (the clock of :attr:`wall_start_s`); ``*_planning_*``:
        only the setpoints sent while avoiding."""
        wall = now_s - self.wall_start_s
        out: dict[str, float] = {
            "setpoints": len(self.setpoint_times_s),
            "late_ticks": self.late_ticks,
            "stale_telemetry_ticks": self.stale_telemetry_ticks,
            "stalls": self.stalls,
            "own_detections_dropped": sum(self.own_detections_dropped.values()),
            "cpu_percent": 100.0 * (time.process_time() - self.cpu_start_s) / max(wall, 1e-9),
        }
        times = np.asarray(self.setpoint_times_s)
        if len(times) > 1:
            gaps = np.diff(times) * 1000.0
            out |= _percentiles("setpoint_interval", gaps)
            busy = np.asarray(self.planning_ticks[1 : len(times)], dtype=bool)  # per gap
            if busy.any():
                out |= _percentiles("setpoint_interval_planning", gaps[busy])
        if self.step_ms:
            out |= _percentiles("step", np.asarray(self.step_ms))
        if self.state_age_ms:
            out |= _percentiles("peer_state_age", np.asarray(self.state_age_ms))
        return out


def _percentiles(name: str, values_ms: np.ndarray) -> dict[str, float]:
    return {
        f"{name}_p50_ms": float(np.percentile(values_ms, 50)),
        f"{name}_p99_ms": float(np.percentile(values_ms, 99)),
        f"{name}_max_ms": float(np.max(values_ms)),
    }


def _origin_lla(scenario: Scenario) -> tuple[float, float, float]:
    """The mission's origin (latitude, longitude, altitude): the config holds exactly three."""
    return cast("tuple[float, float, float]", tuple(scenario.mission.origin_lla))


class AgentRuntime:
    """One agent's flight, from connection to landing."""

    def __init__(
        self,
        options: AgentOptions,
        autopilot: Autopilot,
        bus: PeerBus,
        flight_log: FlightLog,
        planner: Planner | None = None,
    ) -> None:
        self.options = options
        self.autopilot = autopilot
        self.bus = bus
        self.flight_log = flight_log
        self.mission = Mission.from_scenario(options.scenario)
        self.state: AgentState = initial_state(self.mission, options.vehicle_id)
        self.stats = LoopStats(wall_start_s=options.monotonic())
        self._adsb_seq = 0
        swarm = self.options.scenario.swarm
        self._shaper = SetpointShaper(swarm.max_accel_m_s2, swarm.max_speed_m_s)
        self._last_send_s: float | None = None
        self.stage: Stage = "connecting"
        self.epoch_s: float | None = None
        self._stop = asyncio.Event()
        self._last_out: StepOutputs | None = None
        self._exit_action: str | None = None
        self._offboard_since_s = -math.inf
        """When the agent last entered offboard (the loop's clock)."""
        self._failsafe_mode = ""
        """The flight mode the autopilot left offboard for on its own, once it did."""
        self._detail = ""
        self._planner = planner if planner is not None else PlannerProcess(self.mission.planner)

    # ----------------------------------------------------------------- life cycle
    async def run(self) -> int:
        """Fly the mission; 0 when it ended as planned or was stopped on request."""
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError, RuntimeError):
                loop.add_signal_handler(sig, self._on_signal, sig)
        try:
            async with asyncio.TaskGroup() as tasks:
                status = tasks.create_task(self._report_status(), name="status")
                flight = tasks.create_task(self._fly(), name="flight")
                stop = tasks.create_task(self._stop.wait(), name="stop")
                try:
                    await asyncio.wait({flight, stop}, return_when=asyncio.FIRST_COMPLETED)
                finally:
                    for task in (status, flight, stop):
                        task.cancel()
        except* AutopilotError as group:
            exc = group.exceptions[0]
            self.stage, self._detail = "failed", str(exc)
            self.flight_log.event("error", str(exc))
            # No command to an autopilot that failed: PX4 takes its offboard-loss action.
            # The planner still stops and the log still gets the loop's figures.
            self._exit_action = None
            await self._finish()
            raise exc from None
        finally:
            for sig in (signal.SIGINT, signal.SIGTERM):
                with contextlib.suppress(NotImplementedError, RuntimeError):
                    loop.remove_signal_handler(sig)
        if self._exit_action is None and self.stage in ("airborne", "mission", "takeoff"):
            self._exit_action = self.options.on_stop
        await self._finish()
        return 0

    def _on_signal(self, sig: int) -> None:
        log.info("%s: stopping (%s)", signal.Signals(sig).name, self.options.on_stop)
        self.flight_log.event("signal", signal.Signals(sig).name, action=self.options.on_stop)
        self._stop.set()

    async def _finish(self) -> None:
        self._planner.close()
        action = self._exit_action
        try:
            if action == "hold":
                await self.autopilot.hold()
                self.stage = "hold"
            elif action == "failsafe":
                await self._follow_failsafe()
            elif action in ("land", "return"):
                await self._land(action)
        except Exception as exc:  # the log must close whatever the autopilot does
            log.error("could not %s on the way out: %s", action, exc)
        self._publish_status()
        summary = self.stats.summary(self.options.monotonic())
        self.flight_log.event("stopped", self.stage, **summary)
        log.info("loop timing: %s", summary)

    async def _land(self, how: str) -> None:
        self.stage = "landing" if how == "land" else "returning"
        self._publish_status()
        await (self.autopilot.land() if how == "land" else self.autopilot.return_to_launch())
        landed = await self.autopilot.wait_landed(self.options.takeoff_timeout_s * 2)
        self.stage = "landed" if landed else self.stage
        self.flight_log.event("landed" if landed else "landing_timeout", how)

    async def _fly(self) -> None:
        opts, mission = self.options, self.mission
        await self.autopilot.connect(opts.connect_timeout_s)
        self.flight_log.event("connected", "autopilot found")
        await self.autopilot.prepare(_origin_lla(opts.scenario), opts.ready_timeout_s)
        swarm = opts.scenario.swarm
        await self.autopilot.apply_limits(swarm.max_speed_m_s, swarm.max_accel_m_s2)
        await self.autopilot.set_offboard_loss(opts.scenario.mission.offboard_loss)
        if opts.scenario.sensor.source == "adsb":
            await self.autopilot.follow_traffic()
        self.stage = "takeoff"
        self._publish_status()
        await self.autopilot.take_off(mission.altitude_m, opts.takeoff_timeout_s)
        await self.autopilot.start_offboard(5.0)
        self._offboard_since_s = opts.monotonic()
        self.flight_log.event("offboard", "offboard started")
        await self._planner.warm_up()
        self.stage = "airborne"
        log.info("airborne in offboard; waiting for the ground station's start")
        try:
            await self._await_start()
        except _Abort as abort:
            self._exit_action = abort.action
            return
        self.stage = "mission"
        offsets = self.bus.peer_clock_offsets()
        self.flight_log.event(
            "start", "mission started", epoch_unix_s=self.epoch_s,
            clock_ahead_of_peers_s={str(v): round(o, 3) for v, o in sorted(offsets.items())},
        )  # fmt: skip
        log.info("mission started")
        # Everything allocated so far (modules, MAVSDK, Zenoh, the scenario) lives for the
        # whole flight: keep it out of the collector's passes, which otherwise walk it
        # during ticks.
        gc.collect()
        gc.freeze()
        action = await self._control_loop()
        self._exit_action = action

    def _own_detections(
        self, from_bus: tuple[DetectionMsg, ...], telemetry: Telemetry, t_s: float
    ) -> tuple[DetectionMsg, ...]:
        """This vehicle's own returns: from the bus (the world's emulation or an onboard
        perception node) and from the autopilot's ADS-B receiver, each checked as a peer's
        message is; what fails is dropped and counted."""
        reports = self.autopilot.traffic() if self.options.scenario.sensor.source == "adsb" else []
        now = self.options.monotonic()
        own_ne = (float(telemetry.pos_ned_m[0]), float(telemetry.pos_ned_m[1]))
        own_vel = (float(telemetry.vel_ned_m_s[0]), float(telemetry.vel_ned_m_s[1]))
        from_adsb = []
        for report in reports:
            if now - report.received_s > ADSB_MAX_AGE_S:  # heard before the mission began
                self.stats.own_detections_dropped["adsb_stale"] += 1
                continue
            self._adsb_seq += 1
            det = adsb_detection(
                report, _origin_lla(self.options.scenario),
                t_s=t_s - (now - report.received_s), observer_id=self.options.vehicle_id,
                seq=self._adsb_seq, observer_ne_m=own_ne, observer_vel_ne_m_s=own_vel,
                radius_m=self.options.scenario.sensor.adsb_radius_m,
            )  # fmt: skip
            if det is None:
                self.stats.own_detections_dropped["adsb_unusable"] += 1
            else:
                from_adsb.append(det)
        kept = []
        n = self.options.scenario.swarm.size
        for det in (*from_bus, *from_adsb):
            reason = check_own_detection(det, n, self.options.vehicle_id)
            if reason is None:
                kept.append(det)
            else:
                self.stats.own_detections_dropped[reason] += 1
        return tuple(kept)

    async def _await_start(self) -> None:
        """Hold the take-off point (streaming setpoints) until ``start`` arrives."""
        telemetry = self.autopilot.telemetry()
        assert telemetry is not None
        hold = telemetry.pos_ned_m.copy()
        period = 1.0 / self.options.scenario.sim.control_rate_hz
        while self.epoch_s is None or self.options.clock() < self.epoch_s:
            inbox = self.bus.drain()
            for cmd in inbox.commands:
                action = self._command(cmd)
                if action == "start":
                    problem = start_epoch_problem(
                        cmd.epoch_unix_s, self.options.clock()
                    ) or clock_skew_problem(self.bus.peer_clock_offsets())
                    if problem is None:
                        self.epoch_s = cmd.epoch_unix_s
                        self._detail = ""
                    else:
                        self.flight_log.event("start_refused", problem, seq=cmd.seq)
                        log.warning("start refused: %s", problem)
                        self._detail = f"start refused: {problem}"
                elif action in ("land", "return"):
                    raise _Abort(action)
            await self.autopilot.send_setpoint(hold, np.zeros(3), self.mission.heading_rad)
            await self.options.sleep(period)

    # ----------------------------------------------------------------- the loop
    async def _control_loop(self) -> str:
        """Run ``step`` at the control rate until arrival or a command ends the flight;
        returns what the vehicle does next (land, hold or return)."""
        opts = self.options
        assert self.epoch_s is not None
        cfg = opts.scenario.sim
        period = 1.0 / cfg.control_rate_hz
        publish_every = max(1, round(cfg.control_rate_hz / cfg.bus.state_rate_hz))
        planner = self._planner
        holding = False
        try:
            k = 0
            next_tick = last_tick = opts.monotonic()
            lost_planner = False
            stalled_s = 0.0  # how long the loop stood still, until it re-synchronises
            while not self._stop.is_set():
                now = opts.monotonic()
                if now - last_tick >= STALL_S and not holding:
                    stalled_s = now - last_tick
                    self.stats.stalls += 1
                    log.warning("control loop stood still for %.1f s: re-synchronising",
                                stalled_s)  # fmt: skip
                last_tick = now
                t_s = opts.clock() - self.epoch_s
                inbox = self.bus.drain()
                for cmd in inbox.commands:
                    action = self._command(cmd)
                    if action in ("land", "return"):
                        return action
                    if action == "hold" and not holding:
                        holding = True
                        await self.autopilot.hold()
                    elif action == "resume" and holding:
                        holding = False
                        last_tick = await self._reenter_offboard()
                for pid in inbox.left:
                    self.flight_log.event("peer_lost", f"vehicle {pid} left", peer=pid)
                    log.warning("peer %d lost", pid)
                for pid in inbox.joined:
                    self.flight_log.event("peer_joined", f"vehicle {pid} is back", peer=pid)
                    log.info("peer %d joined", pid)
                if self.autopilot.armed() is False:
                    raise AutopilotError(
                        "the autopilot disarmed in flight: it restarted, or cut its motors"
                    )
                if not holding and not stalled_s and self._autopilot_took_over():
                    return "failsafe"
                telemetry = self.autopilot.telemetry()
                if telemetry is None:
                    raise AutopilotError("telemetry stopped")
                silent_s = opts.monotonic() - telemetry.received_s
                if silent_s > AUTOPILOT_SILENT_S and not stalled_s:
                    raise AutopilotError(
                        f"no telemetry from the autopilot for {silent_s:.1f} s: its link is "
                        "lost or it restarted"
                    )
                own_fresh = opts.monotonic() - telemetry.received_s <= STALE_TELEMETRY_S
                if not own_fresh:
                    self.stats.stale_telemetry_ticks += 1
                own_detections = self._own_detections(inbox.own_detections, telemetry, t_s)
                inputs = StepInputs(
                    t_s=t_s,
                    own=VehicleState(telemetry.pos_ned_m, telemetry.vel_ned_m_s),
                    messages=inbox.messages,
                    detections=own_detections,
                    own_plan=planner.ready(),
                )
                for msg in inbox.messages:
                    if isinstance(msg, StateMsg):
                        self.stats.state_age_ms.append(1000.0 * (t_s - msg.t_s))
                t0 = time.perf_counter()
                self.state, out = step(self.state, inputs)
                self.stats.step_ms.append(1000.0 * (time.perf_counter() - t0))
                self._last_out = out
                if stalled_s and opts.monotonic() - telemetry.received_s <= FRESH_TELEMETRY_S:
                    last_tick = await self._resynchronise(stalled_s)
                    stalled_s = 0.0
                if not holding and not stalled_s:
                    sp = out.setpoint
                    await self._send(sp.pos_ned_m, sp.vel_ned_m_s, sp.yaw_rad)
                    self.stats.planning_ticks.append(
                        planner.busy
                        or inputs.own_plan is not None  # it finished since the last setpoint
                        or out.diagnostics.phase is Phase.AVOID
                    )
                if k % publish_every == 0 and own_fresh:
                    self.bus.publish(out.state_msg)
                for det in own_detections:
                    self.bus.publish(det)
                for plan in out.plans:
                    self.bus.publish(plan)
                if out.plan_request is not None:
                    planner.request(out.plan_request)
                if planner.failure is not None and not lost_planner:
                    lost_planner = True
                    self.flight_log.event("planner_lost", planner.failure)
                self.flight_log.tick(inputs, out)
                if out.diagnostics.phase is Phase.ARRIVED:
                    log.info("arrived at t=%.1f s", t_s)
                    return opts.scenario.mission.on_arrival
                k += 1
                next_tick += period
                delay = next_tick - opts.monotonic()
                if delay < 0.0:
                    self.stats.late_ticks += 1
                    next_tick = opts.monotonic()  # do not try to catch up with a burst
                await opts.sleep(max(0.0, delay))
        finally:
            self.flight_log.event("planner", "plans made", plan_latency_ms=planner.latency_ms)
        return self.options.on_stop

    def _command(self, cmd: CommandMsg) -> str:
        """Log a command (the bus delivers only those for this vehicle or all, once)."""
        self.flight_log.event("command", cmd.command, seq=cmd.seq)
        log.info("ground station: %s", cmd.command)
        return cmd.command

    async def _reenter_offboard(self) -> float:
        """Offboard again, the shaper starting from where the vehicle is (not from its last
        setpoint); returns the loop's clock after it, for the time it took is no stall."""
        self._shaper.pos_ne_m = None
        await self.autopilot.start_offboard(5.0)
        self._offboard_since_s = self.options.monotonic()
        return self._offboard_since_s

    def _autopilot_took_over(self) -> bool:
        """Whether the autopilot left offboard on its own (:data:`AUTOPILOT_FAILSAFE_S`);
        logs it once when it did."""
        mode = self.autopilot.flight_mode()
        if mode is None or mode[0] == "OFFBOARD":
            return False
        name, since_s = mode
        if self.options.monotonic() - max(since_s, self._offboard_since_s) < AUTOPILOT_FAILSAFE_S:
            return False
        self._failsafe_mode = name
        text = f"the autopilot left offboard for {name}: the vehicle is out of the mission"
        self.flight_log.event("autopilot_failsafe", text, mode=name)
        log.error("%s", text)
        return True

    async def _follow_failsafe(self) -> None:
        """Leave the vehicle to the autopilot's failsafe (no command), report it, and wait
        for a landing to finish."""
        name = self._failsafe_mode
        self.stage = FAILSAFE_STAGES.get(name, "hold")
        self._detail = f"autopilot failsafe: {name}"
        self._publish_status()
        if self.stage in ("landing", "returning"):
            landed = await self.autopilot.wait_landed(self.options.takeoff_timeout_s * 2)
            self.stage = "landed" if landed else self.stage
            self.flight_log.event("landed" if landed else "landing_timeout", name)

    async def _resynchronise(self, stalled_s: float) -> float:
        """After the loop stood still for ``stalled_s``: no setpoint from before it is sent;
        offboard is entered again (the autopilot took its offboard-loss action if the stall
        outlasted ``COM_OF_LOSS_T``; entering it again when it did not is harmless), and the
        vehicle flies to where its slot is now. Returns :meth:`_reenter_offboard`'s clock."""
        now = await self._reenter_offboard()
        self.flight_log.event(
            "resynchronised",
            f"control loop stood still for {stalled_s:.1f} s: offboard entered again "
            "from where the vehicle is",
            stalled_s=round(stalled_s, 3),
        )
        log.info("re-synchronised after standing still for %.1f s", stalled_s)
        return now

    async def _send(self, pos_ned_m: np.ndarray, vel_ned_m_s: np.ndarray, yaw_rad: float) -> None:
        """Send the step's setpoint, shaped to the swarm's acceleration limit (PX4 does not
        limit it in offboard, :mod:`flightsw.setpoint_shaping`)."""
        now = self.options.monotonic()
        dt = now - self._last_send_s if self._last_send_s is not None else 0.0
        self._last_send_s = now
        pos, vel, acc = self._shaper.shape(pos_ned_m, vel_ned_m_s, min(dt, 0.2))
        await self.autopilot.send_setpoint(pos, vel, yaw_rad, acc)
        self.stats.setpoint_times_s.append(now)

    # ----------------------------------------------------------------- status
    async def _report_status(self) -> None:
        while True:
            self._publish_status()
            await self.options.sleep(self.options.status_period_s)

    def _publish_status(self) -> None:
        d = self._last_out.diagnostics if self._last_out is not None else None
        msg = AgentStatusMsg(
            sender_id=self.options.vehicle_id,
            t_unix_s=self.options.clock(),
            stage=self.stage,
            phase=d.phase.value if d else "",
            leader_id=d.leader_id if d else 0,
            slot=d.slot if d else -1,
            d_rms_m=d.d_rms_m if d is not None and math.isfinite(d.d_rms_m) else None,
            detail=self._detail,
        )
        try:
            self.bus.publish_status(msg)
        except Exception as exc:  # status is best effort; the flight goes on
            log.debug("status not published: %s", exc)


class _Abort(Exception):
    def __init__(self, action: str) -> None:
        super().__init__(action)
        self.action = action
