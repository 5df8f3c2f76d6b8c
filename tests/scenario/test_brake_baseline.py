"""The brake baseline (a method in one module, ``flightsw/core/methods/brake.py``): the
formation stops in its slots while an obstacle crosses ahead, then flies on."""

from __future__ import annotations

from flightsw.scenario_file import load_scenario
from sitl.encounters import Encounter, on_route
from tests.conftest import SCENARIOS
from tests.scenario.flights import fly


def crossing(method: str, obstacles: bool = True):
    """paper_v3's V on a 200 m route; a 3 m obstacle crosses it northwards at 1.5 m/s,
    reaching the route 100 m out at 50 s, about when the swarm would."""
    base = load_scenario(SCENARIOS / "paper_v3.toml")
    obstacle = Encounter((0.0, 100.0), 50.0, (1.5, 0.0), 3.0).obstacle()
    return on_route(base, 200.0, [obstacle] if obstacles else [], time_limit_s=300.0).with_method(
        method
    )


def test_brake_waits_for_a_crossing_obstacle_and_keeps_every_distance():
    s = crossing("brake")
    m = fly(s).metrics
    free = fly(crossing("brake", obstacles=False)).metrics
    assert m.method == "brake" and m.completed and m.collisions == 0
    assert m.threat_s is not None, "the obstacle was met"
    assert m.plan_latency_ms == [] and m.leader_changes == 0, "no plan, slots kept"
    assert m.min_separation_m >= s.swarm.min_separation_m
    assert m.min_obstacle_clearance_m >= s.swarm.min_separation_m
    assert m.mission_time_s >= free.mission_time_s + 3.0, "it stopped for the obstacle"
    cpsr = fly(crossing("cpsr")).metrics
    assert cpsr.completed and cpsr.mission_time_s < m.mission_time_s, "planning is faster"
