"""The metrics only the agents know (threats, plans, safety filter, dropped messages, the
obstacle picture), read from their flight logs after a full-stack run and merged into the
world's result.

The world sees ground truth and what the vehicles publish; what each agent decided lives in
its log. Merging the two gives the full stack the same result fields the fast simulator fills
from its in-process agents.

The track errors are scored by the fast simulator's own referee
(:class:`~sitl.perception_referee.PerceptionReferee`) at every logged tick of every agent,
against the true obstacles: the obstacles' motion is a function of the scenario (in the
log's header) and of mission time, which starts at the start command's epoch for the agents
and the world alike. The line of sight of the radial comparison runs from where the agent
believed it was (its logged own position: the world's truth of the vehicles is sampled at
other instants); the fast simulator takes the true position, the same without position noise.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Iterable
from pathlib import Path

from flightsw.core.agent import Phase
from flightsw.flightlog import FlightLog, read_flight_log
from sitl.obstacles import ObstacleWorld
from sitl.perception_referee import PerceptionReferee
from sitl.scoring import plan_summary

log = logging.getLogger(__name__)


def agent_metrics(flights: Iterable[FlightLog]) -> dict:
    """Result fields from the agents' logs (earliest threat, plans flown and made, safety
    interventions, dropped messages, the loop timing per vehicle)."""
    threat_s: float | None = None
    executed: dict[int, set[int]] = {}
    latency_ms: list[float] = []
    interventions = dropped = 0
    loop: dict[str, dict] = {}
    for flight in flights:
        last = None
        for inputs, out in flight.ticks:
            d = out.diagnostics
            if (
                d.threat is not None
                and d.threat.raised
                and (threat_s is None or inputs.t_s < threat_s)
            ):
                threat_s = inputs.t_s
            if d.phase is Phase.AVOID:
                executed.setdefault(d.plan_epoch, set()).add(d.plan_proposer)
            last = d
        if last is not None:
            interventions += last.safety_interventions
            dropped += sum(last.dropped.values())
        for event in flight.events:
            if event.kind == "planner":
                latency_ms += [float(x) for x in event.fields.get("plan_latency_ms", [])]
            elif event.kind == "bus":
                dropped += sum(int(v) for v in event.fields.values())
            elif event.kind == "stopped":
                loop[str(flight.header.vehicle_id)] = dict(event.fields)
    return {
        "threat_s": threat_s,
        **plan_summary(executed),
        "plan_latency_ms": latency_ms,
        "safety_interventions": interventions,
        "messages_dropped": dropped,
        "agent_loop": loop,
    }


def leader_switches(flight: FlightLog) -> list[tuple[float, int]]:
    """(mission time, new leader) each time this agent's consensus leader changed."""
    switches: list[tuple[float, int]] = []
    last = None
    for (inputs, _), d in zip(flight.ticks, flight.diagnostics, strict=True):
        if d.leader_id and d.leader_id != last:
            if last is not None:
                switches.append((inputs.t_s, d.leader_id))
            last = d.leader_id
    return switches


def perception_metrics(flights: Iterable[FlightLog]) -> dict:
    """Track position and velocity errors and the radial pair (filter and equation 3 on the
    same samples) from the agents' logged diagnostics, against the true obstacles."""
    referee: PerceptionReferee | None = None
    for flight in flights:
        scenario = flight.header.scenario
        world = ObstacleWorld.from_config(scenario.obstacles)
        if referee is None:
            referee = PerceptionReferee(scenario.swarm.size, len(world))
        vehicle = flight.header.vehicle_id - 1
        for inputs, out in flight.ticks:
            t = inputs.t_s
            referee.observe_vehicle(
                t, vehicle, out.diagnostics, world.positions_ne_m(t),
                world.velocities_ne_m_s(t), inputs.own.pos_ned_m[:2],
            )  # fmt: skip
    if referee is None:
        return {}
    return {
        "track_pos_rmse_m": referee.track_pos_rmse_m,
        "track_vel_rmse_m_s": referee.track_vel_rmse_m_s,
        "paper_vel_rmse_m_s": referee.paper_radial_vel_rmse_m_s,
        "track_radial_vel_rmse_m_s": referee.track_radial_vel_rmse_m_s,
        "paper_radial_vel_rmse_m_s": referee.paper_radial_vel_rmse_m_s,
    }


def merge_into_result(result_path: Path, log_paths: Iterable[Path]) -> dict:
    """Complete ``result_path`` (the world's JSON) with :func:`agent_metrics`; returns it."""
    result = json.loads(result_path.read_text())
    flights = []
    for path in log_paths:
        try:
            flights.append(read_flight_log(path))
        except Exception as exc:  # a torn or foreign file must not lose the rest
            log.warning("flight log %s unreadable: %s", path, exc)
    extra = agent_metrics(flights)
    result |= extra | perception_metrics(flights)
    events = result.get("obstacle_events") or []
    if len(events) == 1 and events[0].get("threat_s") is None:  # one obstacle: its threat
        events[0]["threat_s"] = extra["threat_s"]
    result_path.write_text(json.dumps(result, indent=2) + "\n")
    return result
