"""The shared obstacle picture in whole missions (fast simulator)."""

import msgspec
import numpy as np
import pytest

from flightsw.scenario_file import load_scenario
from tests.conftest import SCENARIOS
from tests.scenario.flights import fly


def paper_v3(**sensor):
    s = load_scenario(SCENARIOS / "paper_v3.toml")
    return msgspec.structs.replace(s, sensor=msgspec.structs.replace(s.sensor, **sensor))


@pytest.fixture(scope="module")
def paper_v3_result():
    return fly(paper_v3())


def test_every_drone_holds_the_obstacle(paper_v3_result):
    m = paper_v3_result.metrics
    (events,) = m.obstacle_events
    assert events.held_by == [1, 2, 3]
    assert m.track_pos_rmse_m < 0.5
    assert m.track_vel_rmse_m_s < 0.5
    assert m.false_threats == 0 and m.messages_dropped == 0


def test_filter_beats_the_papers_equation_3_on_the_same_samples(paper_v3_result):
    """Against the fair form of (3): differenced over 1 s, radial speed against the true
    radial speed, the filter's velocity projected on the same line of sight, same samples."""
    m = paper_v3_result.metrics
    assert m.paper_window_s == 1.0
    assert m.paper_vel_rmse_m_s == m.paper_radial_vel_rmse_m_s
    # A working baseline: near its range-noise floor, sqrt(2) * 0.2 m / 1 s = 0.28 m/s.
    assert 0.25 < m.paper_radial_vel_rmse_m_s < 0.45
    # Measured: 0.32 against 0.052 m/s, 6.3 times.
    assert m.paper_radial_vel_rmse_m_s > 4.0 * m.track_radial_vel_rmse_m_s


def test_followers_know_the_obstacle_before_they_see_it(paper_v3_result):
    s = paper_v3_result.series
    seen, held = s.first_seen_s[0], s.first_held_s[0]
    assert seen[0] == np.nanmin(seen), "the leader sees it first"
    for i in (1, 2):
        assert held[i] < seen[i]


def test_drones_without_a_sensor_still_hold_it():
    m = fly(paper_v3(carried_by=[1])).metrics
    (events,) = m.obstacle_events
    assert events.seen_by == [1]
    assert events.held_by == [1, 2, 3]


def test_threat_is_raised_before_the_leader_is_within_twice_the_danger_zone(paper_v3_result):
    m, s = paper_v3_result.metrics, paper_v3_result.series
    (events,) = m.obstacle_events
    assert events.first_detection_s <= events.confirmed_s <= events.threat_s
    k = int(np.searchsorted(s.t_s, events.threat_s))
    leader_to_obstacle = np.linalg.norm(s.pos_ned_m[k, 0, :2] - s.obstacles_ne_m[k, 0])
    assert leader_to_obstacle > 2.0 * events.threat_danger_radius_m
    assert events.threat_s - events.first_detection_s < 2.0


def test_picture_survives_a_lossy_late_bus():
    s = paper_v3()
    bus = msgspec.structs.replace(s.sim.bus, latency_s=0.1, loss=0.2)
    s = msgspec.structs.replace(s, sim=msgspec.structs.replace(s.sim, bus=bus))
    m = fly(s).metrics
    (events,) = m.obstacle_events
    assert events.held_by == [1, 2, 3]
    assert m.threat_s is not None and m.false_threats == 0
