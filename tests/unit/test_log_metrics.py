"""The full stack's obstacle-picture metrics, from the agents' flight logs."""

import json

import pytest

from flightsw.flightlog import read_flight_log
from flightsw.scenario_file import load_scenario
from sitl.fastsim import FastSimOptions, run_fast
from sitl.log_metrics import merge_into_result, perception_metrics
from tests.conftest import SCENARIOS

PERCEPTION_KEYS = (
    "track_pos_rmse_m",
    "track_vel_rmse_m_s",
    "paper_vel_rmse_m_s",
    "track_radial_vel_rmse_m_s",
    "paper_radial_vel_rmse_m_s",
)


@pytest.fixture(scope="module")
def demo_flight(tmp_path_factory):
    """demo_v3 in the fast simulator, every vehicle's flight log written."""
    log_dir = tmp_path_factory.mktemp("logs")
    result = run_fast(load_scenario(SCENARIOS / "demo_v3.toml"), FastSimOptions(log_dir=log_dir))
    return result, sorted(log_dir.glob("vehicle*.mcap"))


def test_the_logs_give_the_fast_simulators_own_figures(demo_flight):
    result, paths = demo_flight
    m = result.metrics
    got = perception_metrics(read_flight_log(p) for p in paths)
    # The same referee on the same samples: every tick of every vehicle is logged, floats
    # round-trip exactly and position noise is off (the logged own position is the true
    # one). Only the order of the sums differs (vehicle by vehicle against tick by tick).
    for key in PERCEPTION_KEYS:
        assert getattr(m, key) is not None, key
        assert got[key] == pytest.approx(getattr(m, key), rel=1e-9), key
    assert m.paper_radial_vel_rmse_m_s > m.track_radial_vel_rmse_m_s


def test_merge_fills_what_the_world_left_empty(demo_flight, tmp_path):
    result, paths = demo_flight
    world = result.metrics.to_json_dict() | dict.fromkeys(PERCEPTION_KEYS)  # as the world writes
    path = tmp_path / "result.json"
    path.write_text(json.dumps(world))
    merged = merge_into_result(path, paths)
    assert json.loads(path.read_text()) == merged
    for key in PERCEPTION_KEYS:
        assert merged[key] == pytest.approx(getattr(result.metrics, key), rel=1e-9), key
    assert merged["paper_window_s"] == 1.0


def test_no_logs_no_figures():
    assert perception_metrics([]) == {}
