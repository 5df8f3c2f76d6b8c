"""Whole missions in the fast simulator, without obstacles."""

import json

import pytest

from flightsw.cli import main
from flightsw.scenario_file import load_scenario
from sitl.fastsim import run_fast
from tests.conftest import SCENARIOS
from tests.scenario.flights import fly

REQUIRED_KEYS = {
    "scenario", "method", "drones", "completed", "mission_time_s", "reform_time_s",
    "min_separation_m", "min_obstacle_clearance_m", "collisions", "leader_changes",
    "path_length_m", "energy_j", "sim_wall_s", "first_detection_s", "threat_s",
    "track_pos_rmse_m", "track_vel_rmse_m_s", "paper_vel_rmse_m_s",
}  # fmt: skip


@pytest.mark.parametrize("name", ["demo_v3", "paper_v3", "paper_v8"])
def test_flies_the_formation_to_its_goal(name):
    scenario = load_scenario(SCENARIOS / f"{name}.toml").without_obstacles()
    m = fly(scenario).metrics
    assert m.completed
    assert m.mission_time_s == pytest.approx(m.ideal_time_s, rel=0.05)
    assert m.collisions == 0
    assert m.min_separation_m >= scenario.swarm.min_separation_m
    assert m.leader_changes == 0
    route_m = abs(scenario.mission.goal_ne_m[1] - scenario.mission.start_ne_m[1])
    for length in m.path_length_m:
        assert route_m * 0.95 < length < route_m * 1.10
    assert all(e > 0 for e in m.energy_j)


def test_paper_no_obstacle_mission_takes_about_166_s():
    m = fly(load_scenario(SCENARIOS / "paper_v3.toml").without_obstacles()).metrics
    assert 166.0 <= m.mission_time_s <= 166.0 * 1.05


def test_same_seed_same_flight_other_seed_other_spawn():
    base = load_scenario(SCENARIOS / "demo_v3.toml").without_obstacles()
    a, b = run_fast(base).series, run_fast(base).series
    assert (a.pos_ned_m == b.pos_ned_m).all()
    c = fly(base.with_method(seed=2)).series
    assert not (a.pos_ned_m[0] == c.pos_ned_m[0]).all()


def test_lossy_late_bus_still_departs_together():
    import msgspec

    base = load_scenario(SCENARIOS / "demo_v3.toml").without_obstacles()
    bus = msgspec.structs.replace(base.sim.bus, latency_s=0.1, loss=0.2)
    lossy = msgspec.structs.replace(base, sim=msgspec.structs.replace(base.sim, bus=bus))
    result = fly(lossy)
    assert result.metrics.completed and result.metrics.collisions == 0
    assert result.metrics.messages_lost > 0
    # Every drone leaves form-up on the same tick: they agreed one departure time.
    phases = result.series.phase
    first_cruise = [list(phases[:, i]).index("cruise") for i in range(phases.shape[1])]
    assert len(set(first_cruise)) == 1


def test_referee_counts_obstacle_collisions_of_a_blind_swarm():
    # No vehicle carries a sensor: the swarm flies straight through the obstacle on its
    # route, and the referee must see it.
    import msgspec

    base = load_scenario(SCENARIOS / "demo_v3.toml")
    blind = msgspec.structs.replace(
        base, sensor=msgspec.structs.replace(base.sensor, carried_by=[])
    )
    m = fly(blind).metrics
    assert m.obstacle_violations >= 1
    assert m.min_obstacle_clearance_m < 0.0


def test_cli_writes_json_and_plot(tmp_path, capsys):
    out, js = tmp_path / "run", tmp_path / "r.json"
    code = main([
        "sim", str(SCENARIOS / "demo_v3.toml"), "--fast", "--no-obstacle",
        "--seed", "3", "--method", "unique", "--json", str(js), "--out", str(out),
        "--set", "swarm.max_speed_m_s=2.5",
    ])  # fmt: skip
    assert code == 0
    data = json.loads(js.read_text())
    assert data["max_speed_m_s"] == 2.5
    assert data.keys() >= REQUIRED_KEYS
    assert data["method"] == "unique" and data["completed"] is True
    assert data["min_obstacle_clearance_m"] is None and data["reform_time_s"] is None
    assert len(data["energy_j"]) == 3
    assert (out / "trajectories.png").stat().st_size > 10_000
    assert (out / "result.json").exists() and (out / "series.npz").exists()
    assert "mission time" in capsys.readouterr().out


@pytest.mark.parametrize("name", ["paper_v3", "paper_v8"])
def test_obstacle_enters_the_leaders_sensor_range_about_30_s_in(name):
    import numpy as np

    scenario = load_scenario(SCENARIOS / f"{name}.toml")
    s = fly(scenario).series
    leader_to_surface = (
        np.linalg.norm(s.pos_ned_m[:, 0, :2] - s.obstacles_ne_m[:, 0, :], axis=1)
        - s.obstacle_radii_m[0]
    )
    t_in_range = s.t_s[np.argmax(leader_to_surface <= scenario.sensor.range_m)]
    assert 28.0 <= t_in_range <= 32.0
