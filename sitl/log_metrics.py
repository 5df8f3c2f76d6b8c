"""The metrics only the agents know (threats, plans, safety filter, dropped messages), read
from their flight logs after a full-stack run and merged into the world's result.

The world sees ground truth and what the vehicles publish; what each agent decided lives in
its log. Merging the two gives the full stack the same result fields the fast simulator fills
from its in-process agents.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Iterable
from pathlib import Path

from flightsw.core.agent import Phase
from flightsw.flightlog import FlightLog, read_flight_log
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
    result |= extra
    events = result.get("obstacle_events") or []
    if len(events) == 1 and events[0].get("threat_s") is None:  # one obstacle: its threat
        events[0]["threat_s"] = extra["threat_s"]
    result_path.write_text(json.dumps(result, indent=2) + "\n")
    return result
