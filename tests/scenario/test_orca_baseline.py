"""The ORCA baseline flies the paper's 3-drone mission: no plan, fixed slots, no collision."""

from flightsw.scenario_file import load_scenario
from tests.conftest import SCENARIOS
from tests.scenario.flights import fly


def test_paper_v3_with_orca_completes_without_collision():
    s = load_scenario(SCENARIOS / "paper_v3.toml").with_method("orca")
    m = fly(s).metrics
    assert m.method == "orca" and m.completed
    assert m.collisions == 0
    assert m.min_separation_m >= s.swarm.min_separation_m
    assert m.min_obstacle_clearance_m >= s.swarm.min_separation_m
    assert m.threat_s is not None, "the obstacle was met"
    assert m.plan_latency_ms == [] and m.leader_changes == 0, "no plan, slots kept"
