"""The figures' numbers: pairwise distances, flight-log traces, and renders of short flown runs."""

from __future__ import annotations

import numpy as np

from flightsw.log_files import newest_log_per_vehicle
from flightsw.scenario_file import load_scenario
from sitl.fastsim import FastSimOptions, run_fast
from sitl.figures import (
    Run,
    find_runs,
    pairwise_distances_m,
    read_agent_trace,
    render_all,
)
from tests.conftest import ROOT, SCENARIOS

GOLDEN = ROOT / "tests" / "data" / "golden_demo_v3_agent1.mcap"


def test_pairwise_distances_by_hand():
    pos = np.array([[[0.0, 0.0], [3.0, 4.0], [0.0, 8.0]]])  # one tick, three drones
    d = pairwise_distances_m(pos)
    assert set(d) == {"D21", "D31", "D32"}
    assert d["D21"][0] == 5.0
    assert d["D31"][0] == 8.0
    assert np.isclose(d["D32"][0], np.hypot(3.0, 4.0))


def test_every_figure_is_written_for_two_methods(tmp_path):
    scenario = load_scenario(SCENARIOS / "demo_v3.toml").without_obstacles()
    for method in ("cpsr", "unique"):
        run_fast(scenario.with_method(method)).save(tmp_path / method)
    runs = find_runs([tmp_path])
    assert [r.metrics.method for r in runs] == ["cpsr", "unique"]
    assert isinstance(runs[0], Run)
    written = render_all(runs, tmp_path / "figures")
    names = {p.name for p in written}
    assert {"traces.png", "mission_time.png", "snapshots_cpsr_3.png", "distances_unique_3.png",
            "formation_cpsr_3.png"} <= names  # fmt: skip
    assert all(p.stat().st_size > 10_000 for p in written)


def test_agent_logs_are_found_newest_per_vehicle_without_what_ifs(tmp_path):
    for name in ("agent1-20260101T000000.mcap", "agent1-20260102T000000.mcap",
                 "agent1-20260102T000000.whatif.mcap", "agent2-20260101T000000.mcap",
                 "agent2-20260101T000000.log", "notes.mcap"):  # fmt: skip
        (tmp_path / name).write_bytes(b"")
    found = [p.name for p in newest_log_per_vehicle(tmp_path)]
    assert found == ["agent1-20260102T000000.mcap", "agent2-20260101T000000.mcap"]
    (tmp_path / "vehicle3.mcap").write_bytes(b"")
    assert [p.name for p in newest_log_per_vehicle(tmp_path)][-1] == "vehicle3.mcap"


def test_a_torn_flight_log_gives_the_trace_up_to_its_last_flush(tmp_path):
    whole = read_agent_trace(GOLDEN)
    assert not whole.truncated
    assert whole.vehicle_id == 1 and len(whole.t_s) > 300
    assert (whole.plan_epoch > 0).any() and (whole.leader_id == 1).any()
    torn = tmp_path / "torn.mcap"
    data = GOLDEN.read_bytes()
    torn.write_bytes(data[: len(data) // 2])
    half = read_agent_trace(torn)
    assert half.truncated
    assert 0 < len(half.t_s) < len(whole.t_s)
    assert np.array_equal(half.d_rms_m, whole.d_rms_m[: len(half.t_s)], equal_nan=True)


def test_the_formation_figure_shows_what_each_vehicle_logged(tmp_path):
    scenario = load_scenario(SCENARIOS / "demo_v3.toml").without_obstacles()
    run_fast(scenario, FastSimOptions(log_dir=tmp_path / "agents")).save(tmp_path)
    (run,) = find_runs([tmp_path])
    assert [a.vehicle_id for a in run.agents] == [1, 2, 3]
    for a in run.agents:
        # Each vehicle's own d_rms follows the ground truth once the mission runs.
        truth = np.interp(a.t_s, run.series.t_s, run.series.d_rms_m)
        late = a.t_s > 5.0
        assert np.abs(a.d_rms_m[late] - truth[late]).max() < 0.5
        assert set(np.unique(a.leader_id[late])) == {1}
    written = render_all([run], tmp_path / "figures")
    assert {p.name for p in written} >= {"formation.png", "distances.png"}
    assert (tmp_path / "figures" / "formation.png").stat().st_size > 40_000
