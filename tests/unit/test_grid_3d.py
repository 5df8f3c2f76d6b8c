"""The 3-D avoidance grid: climbs and descents at the vehicles' rates and their energy,
obstacles bounded in height passed over or under, the level grid's separations kept, and
everything downstream of a plan (its message, setpoints, safety check) in height too."""

import dataclasses
import math

import msgspec
import numpy as np
import pytest

from flightsw.core.avoidance import (
    CLIMB,
    DESCEND,
    DIAGONAL,
    FORWARD,
    FORWARD_RIGHT,
    MOVE_ENERGY,
    MOVES,
    RIGHT,
    STAY,
    TURN2,
    GridFrame,
    VerticalGrid,
    build_problem,
    cell_size_m,
    climb_energy_per_cell,
    evaluate,
    move_steps_3d,
    trajectories,
)
from flightsw.core.config import ObstacleConfig
from flightsw.core.energy import GRAVITY_M_S2, RotorcraftPowerModel
from flightsw.core.ga import GAParams, evolve
from flightsw.core.messages import DetectionMsg, ObstacleEstimate
from flightsw.core.planner import (
    LayeredGrid,
    PlannerParams,
    PlanRequest,
    make_plan,
    plan_altitude,
    plan_clearance_m,
)
from flightsw.core.tracking import TrackerParams, TrackerState, ingest
from flightsw.core.validate import check_message
from flightsw.errors import ConfigError
from flightsw.overrides import apply_overrides
from flightsw.scenario_file import load_scenario
from sitl.encounters import EncounterFamily, draw_encounters, load_family
from tests.conftest import SCENARIOS

MIN_SEP = 2.0
CELL = cell_size_m(MIN_SEP)
FRAME = GridFrame(np.zeros(2), 0.0, CELL, CELL / 2.0, 0.0)
V3 = np.array([[0.0, 0.0], [-8.0, -8.0], [-8.0, 8.0]])
"""A V of three flying north (forward = north), apex first."""


def layered(drones_up_m=(0.0, 0.0, 0.0), band_m=(4.0, 25.0)) -> VerticalGrid:
    return VerticalGrid(
        formation_alt_m=10.0, drones_up_m=drones_up_m, band_m=band_m, climb_energy_per_cell=0.25
    )


def problem(band_m, radius_m=8.0, vertical=True, max_speed_m_s=4.0, drones=V3, **kw):
    obstacle = ObstacleEstimate(
        ne_m=(35.0, 0.0), vel_ne_m_s=(-1.0, 0.0), radius_m=radius_m, altitude_band_m=band_m
    )
    return build_problem(
        drones_ne_m=drones, obstacles=[obstacle], frame=FRAME, min_separation_m=MIN_SEP,
        max_speed_m_s=max_speed_m_s, max_accel_m_s2=2.0, max_horizon=24,
        vertical=(kw.pop("grid", None) or layered()) if vertical else None, **kw,
    )  # fmt: skip


def test_the_level_grid_keeps_its_nine_moves_and_their_costs():
    p = problem((0.0, 11.0), vertical=False, max_speed_m_s=2.0)
    assert p.dims == 2
    assert p.moves is MOVES and p.move_energy is MOVE_ENERGY and p.turn2 is TURN2
    np.testing.assert_array_equal(p.steps_of_move, np.where(DIAGONAL, p.slow_factor, 1.0))
    assert p.obstacles[0].band_cells is None  # the level grid takes every obstacle as tall


def test_a_descent_faster_than_px4_allows_takes_a_slow_step():
    # 4.24 m layers at 2 m/s: 2 m/s up is within MPC_Z_VEL_MAX_UP (3), down is not within
    # MPC_Z_VEL_MAX_DN (1.5): 1.5 cruise steps.
    steps = move_steps_3d(2.0, 4.0, 3.0, 1.5)
    assert steps[FORWARD] == 1.0 and steps[FORWARD_RIGHT] == 1.0
    assert steps[CLIMB] == 1.0 and steps[DESCEND] == 1.5
    at_top_speed = move_steps_3d(2.0, 2.0, 3.0, 1.5)
    assert at_top_speed[FORWARD_RIGHT] == 1.5 and at_top_speed[CLIMB] == 1.0
    assert math.isinf(move_steps_3d(2.0, 4.0, 0.9, 1.5)[CLIMB])  # 2.2 steps: not flown


def test_a_climb_costs_its_work_against_gravity_and_a_descent_recovers_none():
    power = RotorcraftPowerModel()
    cruise_w = float(power.level_power_w(np.asarray(2.0)))
    per_cell = climb_energy_per_cell(power.mass_kg, 2.0, cruise_w)
    # m g h over the energy of flying the same cell at cruise, P(v) h / v.
    h = CELL
    assert per_cell == pytest.approx(power.mass_kg * GRAVITY_M_S2 * h / (cruise_w * h / 2.0))
    assert 0.2 < per_cell < 0.3
    p = problem((0.0, 11.0))
    assert p.move_energy[CLIMB] == pytest.approx(1.0 + 0.25)  # one layer off, plus the work
    assert p.move_energy[DESCEND] == pytest.approx(1.0)
    assert p.move_energy[FORWARD] == 0.0 and p.move_energy[STAY] == 1.0


@pytest.mark.parametrize("max_speed_m_s", [4.0, 2.0])
def test_a_wide_low_obstacle_is_climbed_over_at_less_cost_than_gone_round(max_speed_m_s):
    flat = evolve(problem((0.0, 11.0), vertical=False, max_speed_m_s=max_speed_m_s), GAParams(), 1)
    p = problem((0.0, 11.0), max_speed_m_s=max_speed_m_s)
    result = evolve(p, GAParams(), 1)
    ev = result.evaluation
    assert ev.conflicts[0] == 0 and bool(ev.passed[0])
    pos = trajectories(p, result.rule[None])[0]
    assert pos[:, : int(ev.steps[0]) + 1, 2].max() >= 1  # over it
    assert ev.cost[0] < flat.evaluation.cost[0]
    if max_speed_m_s == 2.0:  # cruising at top speed, the way round is slower too
        assert ev.elapsed_steps[0] < flat.evaluation.elapsed_steps[0]


def test_an_obstacle_taller_than_the_band_is_gone_round():
    p = problem((0.0, 40.0))
    result = evolve(p, GAParams(), 1)
    ev = result.evaluation
    assert ev.conflicts[0] == 0 and bool(ev.passed[0])
    pos = trajectories(p, result.rule[None])[0][:, : int(ev.steps[0]) + 1]
    assert (pos[:, :, 1] != pos[:, :1, 1]).any()  # some drone changed lanes


def test_a_drone_above_the_obstacle_is_clear_of_it_and_one_inside_its_band_is_not():
    one = np.array([[0.0, 0.0]])
    p = problem((0.0, 11.0), radius_m=3.0, drones=one, grid=layered((0.0,)))
    straight = np.full((1, 1, p.horizon), FORWARD)
    assert evaluate(p, straight).conflicts[0] > 0
    over = straight.copy()
    over[0, 0, 0] = CLIMB  # one layer up at once: 14.2 m over a top at 11 m + 2 m + 1 m
    assert evaluate(p, over).conflicts[0] == 0
    late = straight.copy()
    late[0, 0, 4] = CLIMB  # climbing through the band's top while over it
    assert evaluate(p, late).conflicts[0] > 0


def test_two_drones_never_share_a_column_at_different_layers():
    two = np.array([[0.0, 0.0], [0.0, CELL]])  # abreast, one lane apart
    p = problem((0.0, 11.0), radius_m=1.0, drones=two, grid=layered((0.0, 0.0)))
    genes = np.full((1, 2, p.horizon), FORWARD)
    genes[0, 0, 0] = CLIMB
    assert evaluate(p, genes).conflicts[0] == 0
    genes[0, 1, 0] = 8  # forward-left: into the column of the one now above
    assert evaluate(p, genes).conflicts[0] > 0


def test_leaving_the_altitude_band_is_a_conflict():
    one = np.array([[0.0, 0.0]])
    p = problem((0.0, 11.0), radius_m=1.0, drones=one, grid=layered((0.0,), band_m=(10.0, 15.0)))
    assert p.layers == (0, 1)
    genes = np.full((1, 1, p.horizon), FORWARD)
    genes[0, 0, :2] = CLIMB
    assert evaluate(p, genes).conflicts[0] > 0
    genes[0, 0, 1] = FORWARD
    assert evaluate(p, genes).conflicts[0] == 0
    genes[0, 0, 0] = DESCEND
    assert evaluate(p, genes).conflicts[0] > 0


def test_a_sideways_step_keeps_its_level_meaning_on_the_3d_grid():
    p3 = problem((0.0, 11.0))
    p2 = problem((0.0, 11.0), vertical=False)
    genes = np.full((1, 3, p2.horizon), FORWARD)
    genes[0, 1, :2] = RIGHT
    np.testing.assert_array_equal(
        trajectories(p3, genes)[..., :2], trajectories(p2, genes)
    )  # fmt: skip


def request_3d(band_m=(0.0, 11.0)) -> PlanRequest:
    return PlanRequest(
        proposer_id=1, epoch=1, t0_s=10.0, heading_rad=0.0, reference_ne_m=(0.0, 0.0),
        vehicle_ids=(1, 2, 3), vehicles_ne_m=tuple(map(tuple, V3)),
        obstacle_ne_m=(35.0, 0.0), obstacle_vel_ne_m_s=(-1.0, 0.0), obstacle_radius_m=8.0,
        uncertainty_margin_m=0.5, min_separation_m=MIN_SEP, cruise_speed_m_s=2.0,
        max_speed_m_s=2.0, seed=1, max_accel_m_s2=2.0,
        layered=LayeredGrid(band_m=(5.0, 30.0), max_climb_m_s=3.0, max_descent_m_s=1.5,
                            climb_energy_per_cell=0.25),
        formation_alt_m=10.0, vehicles_alt_m=(10.0, 10.0, 10.0),
        obstacle_altitude_band_m=band_m,
    )  # fmt: skip


def test_a_3d_plan_carries_each_vehicles_altitudes_and_is_flown_in_height():
    plan = make_plan(request_3d(), PlannerParams())
    assert len(plan.altitudes_m) == 3
    assert all(len(a) == len(w) for a, w in zip(plan.altitudes_m, plan.waypoints_ne_m, strict=True))
    assert max(max(a) for a in plan.altitudes_m) == pytest.approx(10.0 + CELL)
    assert check_message(plan, swarm_size=3, own_id=2) is None
    alt, rate = plan_altitude(plan, 1, plan.t0_s + 0.5 * plan.step_s)
    assert 10.0 < alt < 10.0 + CELL and rate > 0.0
    # Passing over the obstacle, the plan is clear of it by the height above its top.
    clear = plan_clearance_m(
        plan, 1, t_s=plan.t0_s, obstacle_ne_m=np.array([35.0, 0.0]),
        obstacle_vel_ne_m_s=np.array([-1.0, 0.0]), obstacle_radius_m=8.0,
        obstacle_altitude_band_m=(0.0, 11.0),
    )  # fmt: skip
    assert clear >= MIN_SEP
    tall = plan_clearance_m(
        plan, 1, t_s=plan.t0_s, obstacle_ne_m=np.array([35.0, 0.0]),
        obstacle_vel_ne_m_s=np.array([-1.0, 0.0]), obstacle_radius_m=8.0,
    )  # fmt: skip
    assert tall < 0.0  # the same plan against an obstacle of every altitude


def test_a_level_plan_has_no_altitudes():
    plan = make_plan(dataclasses.replace(request_3d(), layered=None), PlannerParams())
    assert plan.altitudes_m == ()
    assert plan_altitude(plan, 1, plan.t0_s) is None


def test_malformed_altitudes_and_bands_are_dropped():
    plan = make_plan(request_3d(), PlannerParams())
    bad = msgspec.structs.replace(plan, altitudes_m=plan.altitudes_m[:2])
    assert check_message(bad, swarm_size=3, own_id=2) == "bad_plan"
    nan = msgspec.structs.replace(
        plan, altitudes_m=((math.nan, *plan.altitudes_m[0][1:]), *plan.altitudes_m[1:])
    )
    assert check_message(nan, swarm_size=3, own_id=2) == "non_finite"
    upside = msgspec.structs.replace(plan, obstacle_altitude_band_m=(11.0, 0.0))
    assert check_message(upside, swarm_size=3, own_id=2) == "out_of_range"
    det = detection(band=(5.0, math.inf))
    assert check_message(det, swarm_size=3, own_id=2) == "non_finite"


def detection(t_s=1.0, band=None, sender=1) -> DetectionMsg:
    return DetectionMsg(
        sender_id=sender, seq=1, t_s=t_s, observer_ne_m=(0.0, 0.0), observer_vel_ne_m_s=(0.0, 0.0),
        range_m=20.0, bearing_rad=0.0, left_edge_rad=-0.1, right_edge_rad=0.1,
        altitude_band_m=band,
    )  # fmt: skip


def test_the_tracker_averages_the_measured_altitudes():
    params = TrackerParams()
    state = TrackerState()
    for k, band in enumerate([(0.0, 11.0), (0.4, 11.4), (0.2, 11.2)]):
        state = ingest(state, [detection(1.0 + 0.1 * k, band)], 1.0 + 0.1 * k, params)
    state = ingest(state, [], 2.0, params)  # past the re-ordering lag
    (track,) = state.tracks
    assert track.altitude_band_m == pytest.approx((0.2, 11.2))
    plain = TrackerState()
    plain = ingest(plain, [detection(1.0)], 2.0, params)
    assert plain.tracks[0].altitude_band_m is None


def test_scenario_keys_for_height_name_the_mistake():
    with pytest.raises(ValueError, match="bottom < top"):
        ObstacleConfig(start_ne_m=[0.0, 0.0], altitude_band_m=[11.0, 0.0])
    base = load_scenario(SCENARIOS / "overpass_v3.toml")
    with pytest.raises(ConfigError, match=r"must hold mission\.altitude_m"):
        apply_overrides(base, ["method.altitude_band_m=[12.0, 30.0]"])
    with pytest.raises(ConfigError, match=r"allowed: '2d', '3d'"):
        apply_overrides(base, ["method.grid=flat"])


def test_a_family_draws_obstacle_altitudes_within_its_ranges():
    family = load_family(SCENARIOS.parent / "families" / "layered.toml")
    for _, draw in draw_encounters(family, 20):
        bottom, top = draw["altitude_band_m"]
        assert 0.0 <= bottom <= 10.0 and 11.0 <= top <= 26.0
    with pytest.raises(ValueError, match="both or neither"):
        EncounterFamily(bottom_m=[0.0, 5.0])


@pytest.mark.parametrize("band_m", [(0.0, 11.0), (9.5, 20.0)])
def test_a_plan_is_made_while_a_wing_is_still_a_layer_up(band_m):
    """A re-plan while a wing is still up: over a low obstacle it is out of the way; the
    plan is conflict-free and starts the wing where it is."""
    req = dataclasses.replace(request_3d(band_m), vehicles_alt_m=(10.0, 10.0, 10.0 + CELL))
    plan = make_plan(req, PlannerParams())
    assert plan.score < 1000.0  # no conflict
    assert plan.altitudes_m[2][0] == pytest.approx(10.0 + CELL)
