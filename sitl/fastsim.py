"""The fast simulator: every vehicle of a scenario in one process, on simulated time.

Each vehicle has its own agent state and calls the same :func:`flightsw.core.agent.step` the
onboard agent calls; vehicles talk only through the in-memory bus (latency, loss). Vehicles fly
the shared PX4-like dynamics model. Deterministic for a scenario and seed.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flightsw.core.agent import Mission, Phase, VehicleState, initial_state, step
from flightsw.core.agent import StepInputs as AgentInputs
from flightsw.core.config import Scenario
from flightsw.core.messages import PlanMsg
from flightsw.core.planner import make_plan
from flightsw.flightlog import FlightLogWriter, ManualClock
from sitl.bus import InMemoryBus
from sitl.dynamics import Multicopter, MulticopterParams, MulticopterState
from sitl.obstacles import ObstacleWorld
from sitl.perception_referee import PerceptionReferee
from sitl.referee import Referee
from sitl.result import ObstacleEvents, SimMetrics, SimResult, SimSeries
from sitl.sensor import SensorEmulator
from sitl.spawn import scenario_spawn_ne_m


def vehicle_params(scenario: Scenario) -> MulticopterParams:
    """The autopilot limits a scenario asks for (PX4 parameter names)."""
    swarm = scenario.swarm
    return MulticopterParams(
        MPC_XY_VEL_MAX=swarm.max_speed_m_s,
        MPC_ACC_HOR=swarm.max_accel_m_s2,
        accel_noise_m_s2=0.0,
    )


@dataclass(frozen=True)
class FastSimOptions:
    """Run-time choices that are not part of the scenario."""

    remove_at_threat: int | None = None
    """Vehicle id taken out of the flight (its agent silenced, the vehicle landed out of the
    way) the moment the first threat is raised: the fault test of plan agreement."""
    log_dir: Path | None = None
    """Write one flight log per vehicle here (``vehicle<id>.mcap``), log time = simulated."""
    scenario_toml: str | None = None
    """The scenario file's text, for the flight logs' header."""


def _consensus_leader(leaders: list[int]) -> int:
    known = [x for x in leaders if x]
    if not known:
        return 0
    return Counter(known).most_common(1)[0][0]


def _disturbance_reached(
    t_s: float,
    drones_ne_m: np.ndarray,
    obstacle_ne_m: np.ndarray,
    radius_m: float,
    mission: Mission,
    min_separation_m: float,
) -> float | None:
    """``t_s`` if every drone is past the line through the obstacle's centre perpendicular
    to the route (with radius and safety distance as margin), the paper's highest formation
    disturbance, judged from ground truth."""
    u = mission.route.direction_ne
    line = float(obstacle_ne_m @ u) + radius_m + min_separation_m
    ahead = float(np.asarray(mission.route.start_ne_m) @ u) < line  # the obstacle is en route
    return t_s if ahead and bool(((drones_ne_m @ u) > line).all()) else None


def _since(t_s: float | None, t0_s: float | None) -> float | None:
    return None if t_s is None or t0_s is None else t_s - t0_s


def _earliest(times: list[float | None]) -> float | None:
    known = [t for t in times if t is not None]
    return min(known) if known else None


def _first_times(by_obstacle: list[dict[int, float]], n: int) -> np.ndarray:
    """``(k, n)`` first time per obstacle and vehicle index, NaN for never."""
    out = np.full((len(by_obstacle), n), np.nan)
    for j, firsts in enumerate(by_obstacle):
        for i, t in firsts.items():
            out[j, i] = t
    return out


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
                        options.log_dir / f"vehicle{i + 1}.mcap",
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
    rng_noise = np.random.default_rng([seed, 1])
    cfg = scenario.sim
    dt = 1.0 / cfg.control_rate_hz
    sub_dt = dt / cfg.physics_substeps
    publish_every = max(1, round(cfg.control_rate_hz / cfg.bus.state_rate_hz))

    bus = InMemoryBus(n, cfg.bus.latency_s, cfg.bus.loss, rng=np.random.default_rng([seed, 2]))
    world = ObstacleWorld.from_config(scenario.obstacles)
    spawn = scenario_spawn_ne_m(scenario)
    start = np.column_stack([spawn, np.full(n, -mission.altitude_m)])
    vehicles = Multicopter(vehicle_params(scenario), n, rng=np.random.default_rng([seed, 3]))
    truth = MulticopterState.at_rest(start)
    agents = [initial_state(mission, i + 1) for i in range(n)]
    referee = Referee(mission, scenario.swarm.min_separation_m)
    sensor = SensorEmulator(scenario.sensor, n, np.random.default_rng([seed, 4]))
    perception = PerceptionReferee(n, len(world))
    headings = np.full(n, mission.heading_rad)

    max_ticks = math.ceil(scenario.mission.time_limit_s / dt) + 1
    rec_t, rec_pos, rec_vel, rec_obs, rec_phase, rec_leader, rec_drms = ([] for _ in range(7))
    pos_sp = np.empty((n, 3))
    vel_sp = np.empty((n, 3))
    active = np.ones(n, dtype=bool)
    ready_plans: dict[int, PlanMsg] = {}
    plan_latency_ms: list[float] = []
    executed: dict[int, set[int]] = {}
    """Per plan epoch: the proposers whose plans vehicles flew (one, when they agree)."""
    highest_disturbance_s: float | None = None
    reforming_seen, restored_s = False, None

    for k in range(max_ticks):
        t = k * dt
        bus.deliver(t)
        measured = truth.pos_ned_m
        if cfg.position_noise_m > 0.0:
            measured = measured + rng_noise.normal(0.0, cfg.position_noise_m, measured.shape)
        obstacles_now = world.positions_ne_m(t)
        own_detections: list[list] = [[] for _ in range(n)]
        if sensor.due(t):
            scan = sensor.scan(
                t, measured[:, :2], truth.vel_ned_m_s[:, :2], headings,
                obstacles_now, world.radii_m, truth.pos_ned_m[:, :2],
            )  # fmt: skip
            own_detections = scan.detections
            for i in range(n):
                perception.saw(t, i, scan.labels[i])
                for det in scan.detections[i]:
                    bus.publish(t, i, det)
        phases, leaders, slots, diags = [], [], [], []
        for i in range(n):
            if not active[i]:
                phases.append("removed")
                leaders.append(0)
                slots.append(agents[i].slot)
                diags.append(None)
                continue
            inputs = AgentInputs(
                t_s=t,
                own=VehicleState(measured[i], truth.vel_ned_m_s[i]),
                messages=bus.receive(i),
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
                bus.publish(t, i, out.state_msg)
            for plan in out.plans:
                bus.publish(t, i, plan)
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

        if (
            options.remove_at_threat is not None
            and active.all()
            and any(d is not None and d.threat is not None and d.threat.raised for d in diags)
        ):
            gone = options.remove_at_threat - 1
            active[gone] = False
            bus.take_down(gone)
            pos_sp[gone] = truth.pos_ned_m[gone] * [1.0, 1.0, 0.0]  # straight down
            vel_sp[gone] = 0.0
        if highest_disturbance_s is None and len(world):
            highest_disturbance_s = _disturbance_reached(
                t, truth.pos_ned_m[active, :2], obstacles_now[0], world.radii_m[0],
                mission, scenario.swarm.min_separation_m,
            )  # fmt: skip
        flying = [p for p, a in zip(phases, active, strict=True) if a]
        if Phase.REFORM.value in flying:
            reforming_seen = True
        elif reforming_seen and restored_s is None and Phase.AVOID.value not in flying:
            # Every vehicle has left re-formation: each is back within the arrival
            # tolerance of its slot on the moving reference.
            restored_s = t

        perception.observe(t, diags, obstacles_now, world.velocities_ne_m_s(t))
        leader = _consensus_leader(leaders)
        departed = any(p != Phase.FORM_UP.value for p in phases)
        d_rms = referee.observe(
            t,
            truth.pos_ned_m,
            truth.vel_ned_m_s,
            truth.acc_ned_m_s2,
            obstacles_now,
            world.radii_m,
            leader,
            slots,
            departed,
            active,
        )
        rec_t.append(t)
        rec_pos.append(truth.pos_ned_m.copy())
        rec_vel.append(truth.vel_ned_m_s.copy())
        rec_obs.append(obstacles_now)
        rec_phase.append(phases)
        rec_leader.append(leader)
        rec_drms.append(d_rms)

        if referee.completed_s is not None:
            break
        for _ in range(cfg.physics_substeps):
            truth = vehicles.step(truth, sub_dt, pos_sp, vel_sp)

    wall = time.perf_counter() - wall0
    sim_time = rec_t[-1]
    route = mission.route
    depart = referee.depart_s
    ideal = (depart if depart is not None else 0.0) + route.duration_s
    metrics = SimMetrics(
        scenario=scenario.name,
        method=scenario.method.name,
        drones=n,
        seed=seed,
        obstacles=len(world),
        completed=referee.completed_s is not None,
        mission_time_s=referee.completed_s,
        ideal_time_s=ideal,
        depart_time_s=depart,
        reform_time_s=_since(restored_s, _earliest(perception.first_detection_s)),
        min_separation_m=referee.min_separation_seen_m if n > 1 else None,
        min_obstacle_clearance_m=referee.min_obstacle_clearance_m if len(world) else None,
        collisions=referee.collisions,
        separation_violations=referee.separation_violations,
        obstacle_violations=referee.obstacle_violations,
        leader_changes=referee.leader_changes,
        path_length_m=[float(x) for x in referee.path_length_m],
        energy_j=[float(x) for x in referee.energy_j],
        energy_model=referee.power_model.describe(),
        sim_time_s=sim_time,
        sim_wall_s=wall,
        realtime_factor=sim_time / wall if wall > 0 else math.inf,
        messages_sent=bus.sent,
        messages_lost=bus.lost,
        messages_dropped=sum(sum(a.dropped.values()) for a in agents),
        first_detection_s=_earliest(perception.first_detection_s),
        threat_s=_earliest(perception.first_threat_s),
        track_pos_rmse_m=perception.track_pos_rmse_m,
        track_vel_rmse_m_s=perception.track_vel_rmse_m_s,
        paper_vel_rmse_m_s=perception.paper_vel_rmse_m_s,
        false_threats=perception.false_threats,
        first_obstacle_violation_s=referee.first_obstacle_violation_s,
        plan_latency_ms=plan_latency_ms,
        plan_epochs=max(executed, default=0),
        plan_disagreements=sum(len(v) > 1 for v in executed.values()),
        plan_proposers=[min(v) for _, v in sorted(executed.items())],
        highest_disturbance_s=highest_disturbance_s,
        safety_interventions=sum(a.safety_interventions for a in agents),
        obstacle_events=[
            ObstacleEvents(
                first_detection_s=perception.first_detection_s[j],
                confirmed_s=perception.first_confirmed_s[j],
                threat_s=perception.first_threat_s[j],
                threat_danger_radius_m=perception.threat_danger_radius_m[j],
                threat_time_to_impact_s=perception.threat_time_to_impact_s[j],
                seen_by=sorted(i + 1 for i in perception.first_seen_by[j]),
                held_by=sorted(i + 1 for i in perception.first_held_by[j]),
            )
            for j in range(len(world))
        ],
    )
    series = SimSeries(
        t_s=np.asarray(rec_t),
        pos_ned_m=np.asarray(rec_pos),
        vel_ned_m_s=np.asarray(rec_vel),
        obstacles_ne_m=np.asarray(rec_obs).reshape(len(rec_t), len(world), 2),
        obstacle_radii_m=world.radii_m,
        phase=np.asarray(rec_phase),
        leader_id=np.asarray(rec_leader),
        d_rms_m=np.asarray(rec_drms),
        goal_slots_ne_m=mission.tshape(np.asarray(route.goal_ne_m, float)).slots_ne_m()[:n],
        track_pos_err_m=np.asarray(perception.pos_err_series).reshape(len(rec_t), len(world)),
        track_vel_err_m_s=np.asarray(perception.vel_err_series).reshape(len(rec_t), len(world)),
        tracks_held=np.asarray(perception.held_series).reshape(len(rec_t), len(world)),
        first_seen_s=_first_times(perception.first_seen_by, n),
        first_held_s=_first_times(perception.first_held_by, n),
    )
    return SimResult(metrics, series)
