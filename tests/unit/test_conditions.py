"""Field conditions: the preset, the own-state error, gusts and the ground-truth referees."""

import math

import numpy as np
import pytest

from flightsw.core.agent import Mission
from flightsw.core.config import FIELD_CONDITIONS, SimConfig, conditions_preset
from flightsw.overrides import apply_overrides
from flightsw.scenario_file import load_scenario, parse_scenario
from sitl.dynamics import Multicopter, MulticopterParams, MulticopterState
from sitl.referee import Referee, ReformWatch
from sitl.state_error import StateError
from tests.conftest import SCENARIOS

FIELD_FILE = """
[swarm]
size = 3
[mission]
origin_lla = [47.0, 8.0, 400.0]
start_ne_m = [0.0, 0.0]
goal_ne_m = [0.0, 100.0]
[sensor]
dropout = 0.3
[sim]
conditions = "field"
"""


def test_the_field_preset_fills_what_the_file_leaves_out():
    s = parse_scenario(FIELD_FILE)
    assert s.sensor.dropout == 0.3  # the file's own value wins
    assert s.sensor.fov_deg == FIELD_CONDITIONS["sensor.fov_deg"]
    assert s.sim.bus.loss == FIELD_CONDITIONS["sim.bus.loss"]
    assert s.sim.position_noise_m == FIELD_CONDITIONS["sim.position_noise_m"]


def test_set_conditions_applies_the_whole_preset_then_the_other_assignments():
    base = load_scenario(SCENARIOS / "paper_v3.toml")
    field = apply_overrides(base, ["sensor.dropout=0.25", "sim.conditions=field"])
    assert field.sim.conditions == "field"
    assert field.sensor.dropout == 0.25
    assert field.sim.gust_accel_m_s2 == FIELD_CONDITIONS["sim.gust_accel_m_s2"]
    ideal = apply_overrides(field, ["sim.conditions=ideal"])
    assert ideal.sim == base.sim and ideal.sensor == base.sensor


def test_the_ideal_preset_is_every_imperfection_off():
    ideal = conditions_preset("ideal")
    assert ideal.keys() == FIELD_CONDITIONS.keys()
    assert ideal["sensor.fov_deg"] == 360.0
    assert all(v == 0.0 for k, v in ideal.items() if k != "sensor.fov_deg")


def test_position_error_is_gauss_markov_with_the_configured_sigma_and_time():
    cfg = SimConfig(position_noise_m=0.3, position_noise_tau_s=10.0, velocity_noise_m_s=0.1)
    err = StateError(cfg, 200, np.random.default_rng(5))
    dt = 0.05
    samples = []
    for _ in range(2000):
        err.advance(dt)
        samples.append(err.pos_ned_m[:, :2].copy())
    x = np.array(samples)  # (T, n, 2)
    assert np.std(x) == pytest.approx(0.3, rel=0.05)
    assert np.all(err.pos_ned_m[:, 2] == 0.0)
    lag = round(10.0 / dt)  # one correlation time: autocorrelation 1/e
    rho = np.mean(x[lag:] * x[:-lag]) / np.mean(x * x)
    assert rho == pytest.approx(math.exp(-1.0), abs=0.06)
    assert np.std(err.vel_ned_m_s[:, :2]) == pytest.approx(0.1, rel=0.15)


def test_gusts_are_correlated_over_their_time_constant_and_seeded():
    params = MulticopterParams(accel_noise_m_s2=0.5, gust_tau_s=2.0)
    model = Multicopter(params, 400, rng=np.random.default_rng(3))
    draws = np.array([model._disturbance(0.025)[:, 0] for _ in range(400)])
    assert np.std(draws[200:]) == pytest.approx(0.5, rel=0.1)
    step = np.corrcoef(draws[:-1].ravel(), draws[1:].ravel())[0, 1]
    assert step == pytest.approx(math.exp(-0.025 / 2.0), abs=0.01)
    again = Multicopter(params, 400, rng=np.random.default_rng(3))
    assert np.array_equal(again._disturbance(0.025)[:, 0], draws[0])


def test_white_gusts_are_unchanged_by_the_time_constant_field():
    a = Multicopter(MulticopterParams(accel_noise_m_s2=0.5), 2, rng=np.random.default_rng(1))
    rng = np.random.default_rng(1)
    assert np.array_equal(a._disturbance(0.025), 0.5 * rng.standard_normal((2, 3)))
    state = MulticopterState.at_rest(np.zeros((2, 3)))
    assert a.step(state, 0.025, np.zeros((2, 3))).pos_ned_m.shape == (2, 3)


@pytest.fixture
def mission():
    return Mission.from_scenario(load_scenario(SCENARIOS / "demo_v3.toml"))


def test_a_pass_between_two_control_ticks_is_seen_at_the_substep(mission):
    ref = Referee(mission, min_separation_m=2.0)
    pos = np.array([[0.0, 0.0, -10.0], [0.0, 10.0, -10.0], [0.0, 20.0, -10.0]])
    obstacle, radius = np.array([[0.0, 11.5]]), np.array([0.5])
    ref.check_separations(0.0, pos, obstacle, radius, np.ones(3, dtype=bool))
    assert ref.obstacle_violations == 1 and ref.min_obstacle_clearance_m == pytest.approx(1.0)


def test_reform_watch_needs_a_disturbance_then_every_drone_in_its_slot(mission):
    watch = ReformWatch(mission)
    on_route = mission.tshape(np.array([0.0, 40.0])).slots_ne_m()[:3]
    watch.observe(10.0, on_route, since_s=12.0)  # before the first detection: not judged
    watch.observe(13.0, on_route, since_s=12.0)
    assert watch.disturbed_s is None
    off = on_route.copy()
    off[0] += [3.0, 0.0]  # the apex 3 m off its slot
    watch.observe(14.0, off, since_s=12.0)
    assert watch.disturbed_s == 14.0 and watch.restored_s is None
    near = on_route.copy()
    near[0] += [1.2, 0.0]
    watch.observe(15.0, near, since_s=12.0)
    assert watch.restored_s is None  # 1.2 m from the slot is not restored
    lagging = on_route + mission.route.direction_ne * -5.0  # behind the route point, in shape
    watch.observe(16.0, lagging, since_s=12.0)
    assert watch.restored_s == 16.0
