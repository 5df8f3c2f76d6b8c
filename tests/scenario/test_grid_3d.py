"""The 3-D grid in whole missions: over a low obstacle and back down to the formation's
altitude, round a tall one, with several at once and in field conditions, never closer
than the separation."""

import msgspec
import numpy as np
import pytest

from flightsw.core.config import ObstacleConfig
from flightsw.overrides import apply_overrides
from flightsw.scenario_file import load_scenario
from tests.conftest import SCENARIOS
from tests.scenario.flights import fly

OVERPASS = load_scenario(SCENARIOS / "overpass_v3.toml")


def assert_safe(m, s):
    assert m.completed
    assert m.collisions == 0
    assert m.min_separation_m >= s.swarm.min_separation_m
    assert m.min_obstacle_clearance_m >= s.swarm.min_separation_m


def altitudes_m(result) -> np.ndarray:
    return -np.asarray(result.series.pos_ned_m)[:, :, 2]


def test_the_swarm_climbs_over_a_low_obstacle_and_comes_back_down():
    r = fly(OVERPASS)
    assert_safe(r.metrics, OVERPASS)
    alt = altitudes_m(r)
    assert alt.max() >= OVERPASS.mission.altitude_m + 3.0  # a layer up, over its 11 m top
    assert np.abs(alt[-1] - OVERPASS.mission.altitude_m).max() < 0.3  # back at 10 m
    assert r.metrics.plan_epochs == 1


def test_cruising_at_top_speed_the_climb_saves_the_time_the_way_round_loses():
    """On the level grid the swarm swerves round the 16 m-wide obstacle and, with no speed
    to spare, arrives late by the ground it lost (178.1 s); over it, it loses almost none
    (169.3 s, the route alone taking 166 s)."""
    level = apply_overrides(OVERPASS, ["method.grid=2d"])
    flat, over = fly(level), fly(OVERPASS)
    assert_safe(flat.metrics, level)
    assert altitudes_m(flat).max() < OVERPASS.mission.altitude_m + 0.5  # level throughout
    assert over.metrics.mission_time_s <= flat.metrics.mission_time_s - 5.0


def test_an_obstacle_too_tall_to_climb_over_is_gone_round_on_the_3d_grid():
    tall = msgspec.structs.replace(
        OVERPASS.obstacles[0], radius_m=4.0, altitude_band_m=[0.0, 40.0]
    )  # fmt: skip
    s = msgspec.structs.replace(OVERPASS, obstacles=[tall])
    r = fly(s)
    assert_safe(r.metrics, s)
    north = np.asarray(r.series.pos_ned_m)[:, :, 0]
    assert np.ptp(north, axis=0).max() > 2.0  # someone changed lanes


def test_a_low_obstacle_and_a_tall_crossing_one_are_planned_for_together():
    crossing = ObstacleConfig(
        start_ne_m=[78.0, 150.0], velocity_ne_m_s=[-1.0, 0.0], radius_m=3.0
    )  # fmt: skip
    s = msgspec.structs.replace(OVERPASS, obstacles=[*OVERPASS.obstacles, crossing])
    r = fly(s)
    assert_safe(r.metrics, s)
    assert r.metrics.highest_disturbance_s is not None


@pytest.mark.parametrize("seed", [1, 2])
def test_over_the_obstacle_in_field_conditions(seed):
    s = apply_overrides(OVERPASS, ["sim.conditions=field", f"method.seed={seed}"])
    r = fly(s)
    assert_safe(r.metrics, s)
    assert altitudes_m(r).max() >= OVERPASS.mission.altitude_m + 3.0


@pytest.mark.parametrize("grid", ["2d", "3d"])
def test_an_obstacle_passing_overhead_is_no_threat(grid):
    high = msgspec.structs.replace(OVERPASS.obstacles[0], altitude_band_m=[16.0, 30.0])
    s = apply_overrides(
        msgspec.structs.replace(OVERPASS, obstacles=[high]), [f"method.grid={grid}"]
    )  # fmt: skip
    r = fly(s)
    assert_safe(r.metrics, s)
    assert r.metrics.plan_epochs == 0 and r.metrics.threat_s is None
