"""The fast simulator: every vehicle of a scenario in one process, on simulated time.

Each vehicle has its own agent state and calls the same :func:`flightsw.core.agent.step` the
onboard agent calls; vehicles talk only through the in-memory bus (latency, loss). Vehicles fly
the shared PX4-like dynamics model. Deterministic for a scenario and seed.
"""

from __future__ import annotations

import math
import time
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path

import msgspec
import numpy as np

from flightsw.core.agent import Mission, Phase, VehicleState, initial_state, step
from flightsw.core.agent import StepInputs as AgentInputs
from flightsw.core.config import Scenario
from flightsw.core.messages import PlanMsg
from flightsw.core.planner import make_plan
from flightsw.flightlog import FlightLogWriter, ManualClock
from flightsw.log_files import sim_log_path
from sitl.bus import InMemoryBus
from sitl.dynamics import Multicopter, MulticopterParams, MulticopterState
from sitl.obstacles import ObstacleWorld
from sitl.result import SimResult
from sitl.scoring import MissionScorer, TransportStats
from sitl.sensor import SensorEmulator, as_emulated
from sitl.spawn import scenario_spawn_ne_m
from sitl.state_error import StateError


def vehicle_params(scenario: Scenario) -> MulticopterParams:
    """The autopilot limits a scenario asks for (PX4 parameter names), and its gusts."""
    swarm = scenario.swarm
    return MulticopterParams(
        MPC_XY_VEL_MAX=swarm.max_speed_m_s,
        MPC_ACC_HOR=swarm.max_accel_m_s2,
        accel_noise_m_s2=scenario.sim.gust_accel_m_s2,
        gust_tau_s=scenario.sim.gust_tau_s,
    )


@dataclass(frozen=True)
class FastSimOptions:
    """Run-time choices that are not part of the scenario."""

    remove_at_threat: int | None = None
    """Vehicle id whose agent falls silent the moment the first threat is raised (the fault
    test of plan agreement); its vehicle holds where it is, as PX4 does on offboard loss."""
    remove_at_s: tuple[int, float] | None = None
    """``(vehicle id, t_s)``: the same, at a given time."""
    clock_skew_s: tuple[int, float] | None = None
    """``(vehicle id, s)``: that agent's clock is this far ahead of the others' (behind when
    negative), for its ticks, the time stamps of what it sends and its own sensor's returns;
    the swarm's mission clock and the world keep true time. Within
    :data:`flightsw.wire.CLOCK_SKEW_MAX_S` the agent runtime flies with such a clock."""
    log_dir: Path | None = None
    """Write one flight log per vehicle here (``vehicle<id>.mcap``), log time = simulated."""
    scenario_toml: str | None = None
    """The scenario file's text, for the flight logs' header."""


def run_fast(scenario: Scenario, options: FastSimOptions | None = None) -> SimResult:
    """Fly ``scenario`` to completion (or its time limit) and return the result."""
    options = options or FastSimOptions()
    with ExitStack() as stack:
        logs = []
        clock = ManualClock()  # the flight logs' time: simulated
        if options.log_dir is not None:
            options.log_dir.mkdir(parents=True, exist_ok=True)
            logs = [
                stack.enter_context(
                    FlightLogWriter(
                        sim_log_path(options.log_dir, i + 1),
                        scenario=scenario,
                        vehicle_id=i + 1,
                        scenario_toml=options.scenario_toml,
                        clock_ns=clock,
                    )
                )
                for i in range(scenario.swarm.size)
            ]
        return _run(scenario, options, logs, clock)


def _run(
    scenario: Scenario, options: FastSimOptions, logs: list[FlightLogWriter], clock: ManualClock
) -> SimResult:
    wall0 = time.perf_counter()
    n = scenario.swarm.size
    mission = Mission.from_scenario(scenario)
    seed = scenario.method.seed
    cfg = scenario.sim
    dt = 1.0 / cfg.control_rate_hz
    sub_dt = dt / cfg.physics_substeps
    publish_every = max(1, round(cfg.control_rate_hz / cfg.bus.state_rate_hz))

    bus = InMemoryBus(
        n, cfg.bus.latency_s, cfg.bus.loss, cfg.bus.jitter_s, rng=np.random.default_rng([seed, 2])
    )
    now_s = [0.0]  # the bus's clock: mission time
    ends = [bus.endpoint(i, lambda: now_s[0]) for i in range(n)]
    own_error = StateError(cfg, n, np.random.default_rng([seed, 1]))
    world = ObstacleWorld.from_config(scenario.obstacles)
    spawn = scenario_spawn_ne_m(scenario)
    start = np.column_stack([spawn, np.full(n, -mission.altitude_m)])
    vehicles = Multicopter(vehicle_params(scenario), n, rng=np.random.default_rng([seed, 3]))
    truth = MulticopterState.at_rest(start)
    agents = [initial_state(mission, i + 1) for i in range(n)]
    scorer = MissionScorer(scenario, mission, world)
    sensor = SensorEmulator(as_emulated(scenario.sensor), n, np.random.default_rng([seed, 4]))
    headings = np.full(n, mission.heading_rad)

    max_ticks = math.ceil(scenario.mission.time_limit_s / dt) + 1
    pos_sp = np.empty((n, 3))
    vel_sp = np.empty((n, 3))
    active = np.ones(n, dtype=bool)
    ready_plans: dict[int, PlanMsg] = {}
    plan_latency_ms: list[float] = []
    executed: dict[int, set[int]] = {}
    """Per plan epoch: the proposers whose plans vehicles flew (one, when they agree)."""

    skew_s = [0.0] * n
    if options.clock_skew_s is not None:
        skew_s[options.clock_skew_s[0] - 1] = float(options.clock_skew_s[1])

    for k in range(max_ticks):
        t = k * dt
        now_s[0] = t
        bus.deliver(t)
        measured, measured_vel = truth.pos_ned_m, truth.vel_ned_m_s
        if own_error.enabled:
            own_error.advance(dt)
            measured = measured + own_error.pos_ned_m
            measured_vel = measured_vel + own_error.vel_ned_m_s
        obstacles_now = world.positions_ne_m(t)
        own_detections: list[list] = [[] for _ in range(n)]
        if sensor.due(t):
            scan = sensor.scan(
                t, measured[:, :2], measured_vel[:, :2], headings,
                obstacles_now, world.radii_m, truth.pos_ned_m[:, :2], world.bands_m,
            )  # fmt: skip
            own_detections = scan.detections
            for i in range(n):
                scorer.saw(t, i, scan.labels[i])
                if skew_s[i]:
                    own_detections[i] = [
                        msgspec.structs.replace(d, t_s=d.t_s + skew_s[i]) for d in own_detections[i]
                    ]
                for det in own_detections[i]:
                    ends[i].publish(det)
        phases, leaders, slots, diags = [], [], [], []
        for i in range(n):
            if not active[i]:
                phases.append("removed")
                leaders.append(0)
                slots.append(agents[i].slot)
                diags.append(None)
                continue
            inputs = AgentInputs(
                t_s=t + skew_s[i],
                own=VehicleState(measured[i], measured_vel[i]),
                messages=ends[i].drain().messages,
                messages_checked=True,  # made by the agents above, never off a network
                detections=tuple(own_detections[i]),
                own_plan=ready_plans.pop(i, None),
            )
            agents[i], out = step(agents[i], inputs)
            if logs:
                clock.ns = round(t * 1e9)
                logs[i].tick(inputs, out)
            pos_sp[i] = out.setpoint.pos_ned_m
            vel_sp[i] = out.setpoint.vel_ned_m_s
            if k % publish_every == 0:
                ends[i].publish(out.state_msg)
            for plan in out.plans:
                ends[i].publish(plan)
            if out.plan_request is not None:
                # The planner runs off the control loop: its plan is an input of the next
                # tick (deterministic), its wall time is recorded as the latency.
                t_plan = time.perf_counter()
                ready_plans[i] = make_plan(out.plan_request, mission.planner)
                plan_latency_ms.append(1000.0 * (time.perf_counter() - t_plan))
            d = out.diagnostics
            phases.append(d.phase.value)
            leaders.append(d.leader_id)
            slots.append(d.slot)
            diags.append(d)
            if d.phase is Phase.AVOID:
                executed.setdefault(d.plan_epoch, set()).add(d.plan_proposer)

        threatened = any(d is not None and d.threat is not None and d.threat.raised for d in diags)
        if active.all() and (
            (options.remove_at_threat is not None and threatened)
            or (options.remove_at_s is not None and t >= options.remove_at_s[1])
        ):
            vid = options.remove_at_threat or options.remove_at_s[0]  # type: ignore[index]
            gone = vid - 1
            active[gone] = False
            bus.take_down(gone)
            hold_ne = truth.pos_ned_m[gone].copy()  # PX4's offboard-loss failsafe: hold here
        if not active.all():
            pos_sp[gone] = hold_ne
            vel_sp[gone] = 0.0
        scorer.observe(
            t, truth.pos_ned_m, truth.vel_ned_m_s, truth.acc_ned_m_s2,
            phases, leaders, slots, active, diags,
        )  # fmt: skip

        if scorer.completed:
            break
        if own_error.enabled:
            # The autopilot flies its estimate: where it believes the setpoint is reached,
            # the vehicle is off by the estimate's error.
            fly_pos, fly_vel = pos_sp - own_error.pos_ned_m, vel_sp - own_error.vel_ned_m_s
        else:
            fly_pos, fly_vel = pos_sp, vel_sp
        for j in range(cfg.physics_substeps):
            truth = vehicles.step(truth, sub_dt, fly_pos, fly_vel)
            if j < cfg.physics_substeps - 1:  # the last substep is the next tick's instant
                scorer.substep(t + (j + 1) * sub_dt, truth.pos_ned_m, active)

    return scorer.result(
        TransportStats(
            sim_wall_s=time.perf_counter() - wall0,
            messages_sent=bus.sent,
            messages_lost=bus.lost,
            messages_dropped=sum(sum(a.dropped.values()) for a in agents),
            plan_latency_ms=plan_latency_ms,
            executed=executed,
            safety_interventions=sum(a.safety_interventions for a in agents),
        )
    )
