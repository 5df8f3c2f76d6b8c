"""The avoidance grid and the genetic algorithm: plans are conflict-free, deterministic,
and no busier than they need to be."""

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flightsw.core.avoidance import (
    FORWARD,
    FORWARD_LEFT,
    FORWARD_RIGHT,
    LEFT,
    RIGHT,
    FitnessWeights,
    GridFrame,
    build_problem,
    cell_size_m,
    closest_in_step_d2,
    done_at,
    evaluate,
    pass_direction,
    step_durations,
    trajectories,
)
from flightsw.core.avoidance_exact import solve_exact
from flightsw.core.formation import line_slots_fr_m, v2_slots_fr_m, v_slots_fr_m
from flightsw.core.ga import GAParams, evolve
from flightsw.core.messages import ObstacleEstimate, PlanMsg
from flightsw.core.planner import (
    PlannerParams,
    PlanRequest,
    goal_steps,
    make_plan,
    plan_clearance_m,
    plan_setpoint,
)
from flightsw.core.tshape import fr_to_ne

MIN_SEP = 2.0


def request(slots_fr, heading, obstacle_fr, obstacle_vel_fr, radius, seed=1, ref=(0.0, 0.0)):
    ref = np.asarray(ref, float)
    drones = ref + fr_to_ne(np.asarray(slots_fr, float), heading)
    obs = ref + fr_to_ne(np.asarray(obstacle_fr, float), heading)
    vel = fr_to_ne(np.asarray(obstacle_vel_fr, float), heading)
    return PlanRequest(
        proposer_id=1, epoch=1, t0_s=10.0, heading_rad=heading,
        reference_ne_m=(float(ref[0]), float(ref[1])),
        vehicle_ids=tuple(range(1, len(drones) + 1)),
        vehicles_ne_m=tuple((float(p[0]), float(p[1])) for p in drones),
        obstacle_ne_m=(float(obs[0]), float(obs[1])),
        obstacle_vel_ne_m_s=(float(vel[0]), float(vel[1])),
        obstacle_radius_m=radius, uncertainty_margin_m=0.5, min_separation_m=MIN_SEP,
        cruise_speed_m_s=2.0, max_speed_m_s=4.0, seed=seed,
    )  # fmt: skip


def problem_for(drones_ne_m, obstacle_ne_m, frame, **given):
    """``build_problem`` for drones and a 1 m obstacle standing at ``obstacle_ne_m``, no
    uncertainty margin, the test separation, 4 m/s top speed (``given`` changes any of it)."""
    obstacle = {
        "vel_ne_m_s": tuple(given.pop("obstacle_vel_ne_m_s", (0.0, 0.0))),
        "radius_m": given.pop("obstacle_radius_m", 1.0),
        "uncertainty_margin_m": given.pop("uncertainty_margin_m", 0.0),
    }
    usual = {"min_separation_m": MIN_SEP, "max_speed_m_s": 4.0}
    return build_problem(
        drones_ne_m=drones_ne_m,
        obstacles=[ObstacleEstimate(ne_m=tuple(obstacle_ne_m), **obstacle)],
        frame=frame,
        **(usual | given),
    )


def continuous_check(plan, req, samples_per_step=10):
    """Independent of the grid: sample the plan in time and measure real distances (to the
    surface of the nearest of the request's obstacles)."""
    n_wp = len(plan.waypoints_ne_m[0])
    ts = plan.t0_s + np.linspace(0, (n_wp - 1) * plan.step_s, (n_wp - 1) * samples_per_step + 1)
    min_pair, min_obs = math.inf, math.inf
    for t in ts:
        pos = np.array([plan_setpoint(plan, i, t)[0] for i in plan.vehicle_ids])
        for ob in req.obstacles():
            at = np.asarray(ob.ne_m) + np.asarray(ob.vel_ne_m_s) * (t - plan.t0_s)
            min_obs = min(min_obs, float(np.linalg.norm(pos - at, axis=1).min()) - ob.radius_m)
        if len(pos) > 1:
            d = np.linalg.norm(pos[:, None] - pos[None], axis=2) + np.eye(len(pos)) * 1e9
            min_pair = min(min_pair, float(d.min()))
    return min_pair, min_obs


FORMATIONS = {"v": v_slots_fr_m, "v2": v2_slots_fr_m, "line": line_slots_fr_m}


@settings(max_examples=30)
@given(
    formation=st.sampled_from(sorted(FORMATIONS)),
    n=st.integers(1, 8),
    heading=st.floats(-math.pi, math.pi),
    ahead=st.floats(25.0, 45.0),
    offset=st.floats(-8.0, 8.0),
    speed=st.floats(0.0, 2.0),
    course=st.floats(-math.pi, math.pi),
    radius=st.floats(1.0, 5.0),
    seed=st.integers(0, 1000),
)
def test_a_returned_plan_never_has_a_conflict(
    formation, n, heading, ahead, offset, speed, course, radius, seed
):
    slots = FORMATIONS[formation](n, 8.0)
    slots = slots - slots.mean(axis=0)
    obstacle = (slots[:, 0].max() + ahead + radius, offset)
    vel = (speed * math.cos(course), speed * math.sin(course))
    req = request(slots, heading, obstacle, vel, radius, seed=seed)
    plan = make_plan(req, PlannerParams())
    min_pair, min_obs = continuous_check(plan, req)
    assert min_pair >= MIN_SEP - 1e-6
    assert min_obs >= MIN_SEP - 1e-6


def test_same_inputs_and_seed_give_the_same_plan():
    slots = v_slots_fr_m(3, 8.0)
    req = request(slots - slots.mean(0), 0.3, (30.0, -1.0), (-1.0, 0.0), 3.0, seed=7)
    assert make_plan(req, PlannerParams()) == make_plan(req, PlannerParams())
    other = make_plan(request(slots - slots.mean(0), 0.3, (30.0, -1.0), (-1.0, 0.0), 3.0,
                              seed=8), PlannerParams())  # fmt: skip
    assert other.epoch == 1  # a different seed is allowed to find a different plan


def test_a_drone_far_from_the_obstacle_keeps_going_straight():
    slots = line_slots_fr_m(5, 10.0)  # abreast, 40 m wide
    heading = 1.0
    # A small obstacle straight ahead of the rightmost drone.
    right = slots[:, 1].argmax()
    req = request(slots, heading, (30.0, slots[right, 1]), (-1.0, 0.0), 1.5)
    plan = make_plan(req, PlannerParams())
    far = slots[:, 1].argmin()  # 40 m to the left of it
    wps = np.asarray(plan.waypoints_ne_m[far])
    lateral = (wps - wps[0]) @ np.array([-math.sin(heading), math.cos(heading)])
    assert np.abs(lateral).max() < 1e-9
    moved = np.asarray(plan.waypoints_ne_m[right])
    lateral_r = (moved - moved[0]) @ np.array([-math.sin(heading), math.cos(heading)])
    assert np.abs(lateral_r).max() > 1.0, "the drone in the way steps aside"


def small_problem(seed):
    rng = np.random.default_rng(seed)
    n = 2
    frame = GridFrame(np.zeros(2), 0.0, cell_size_m(MIN_SEP), cell_size_m(MIN_SEP) / 2.0, 0.0)
    drones = np.array([[0.0, 0.0], [-5.0, 5.0]])[:n] + rng.normal(0, 0.3, (n, 2))
    obs = np.array([rng.uniform(16, 22), rng.uniform(-3, 3)])
    vel = np.array([rng.uniform(-2, 0), 0.0])
    return problem_for(
        drones_ne_m=drones,
        obstacle_ne_m=obs,
        obstacle_vel_ne_m_s=vel,
        obstacle_radius_m=rng.uniform(1, 2.5),
        uncertainty_margin_m=0.3,
        frame=frame,
        max_horizon=9,
    )


def exact_rule_checked(problem):
    """The exact solver's rule, padded to the horizon and evaluated by the GA's fitness: it
    has no conflict and costs what the solver says."""
    exact = solve_exact(problem)
    assert exact.rule is not None
    padded = np.pad(exact.rule, ((0, 0), (0, problem.horizon - exact.rule.shape[1])),
                    constant_values=FORWARD)  # fmt: skip
    check = evaluate(problem, padded[None])
    assert check.conflicts[0] == 0
    assert check.cost[0] == pytest.approx(exact.fitness)
    return exact, check


@pytest.mark.parametrize("seed", range(4))
def test_ga_is_close_to_the_exact_optimum_on_small_problems(seed):
    problem = small_problem(seed)
    ga = evolve(problem, GAParams(), seed)
    # The exact rule costs the same under the GA's own fitness (without its clearance
    # tie-breaker), and no more than the GA's best.
    exact, check = exact_rule_checked(problem)
    assert 0.0 <= check.tie_break[0] <= problem.weights.clearance
    assert exact.fitness <= ga.evaluation.cost[0] + 1e-9
    assert ga.evaluation.cost[0] <= 1.05 * exact.fitness


def test_exact_solver_straight_on_without_obstacle_in_the_way():
    frame = GridFrame(np.zeros(2), 0.0, cell_size_m(MIN_SEP), 1.0, 0.0)
    problem = problem_for(
        drones_ne_m=np.array([[0.0, 0.0]]),
        obstacle_ne_m=np.array([12.0, 40.0]),
        frame=frame,
        max_horizon=12,
    )
    exact = solve_exact(problem)
    w = FitnessWeights()
    # One drone, 40 m to the side: it passes the line after K straight steps, which cost no
    # energy (it keeps its place in the formation).
    assert (exact.rule == FORWARD).all()
    assert exact.energy == 0
    assert exact.fitness == pytest.approx(w.time * exact.steps)


def test_fitness_history_never_gets_worse():
    res = evolve(small_problem(9), GAParams(), 3)
    assert all(b <= a + 1e-12 for a, b in zip(res.best_fitness, res.best_fitness[1:], strict=False))


def test_conflict_rules_guarantee_the_cell_spacing_for_every_pair_of_moves():
    """Exhaustive: two drones in distinct cells up to two apart, every pair of moves. When
    the fitness sees no conflict, they stay at least cell/√2 apart throughout the step."""
    import itertools

    from flightsw.core.avoidance import MOVES, AvoidanceProblem, GridObstacle

    checked = 0
    for d in itertools.product(range(-2, 3), repeat=2):
        if d == (0, 0):
            continue
        far = GridObstacle(np.array([[99.0, 99.0]] * 2), 0.5, 0.0)
        problem = AvoidanceProblem(
            start_cells=np.array([[0, 0], d]), obstacles=(far,), horizon=1, half_width_cells=9,
            diagonal_allowed=True,
        )  # fmt: skip
        genes = np.array(list(itertools.product(range(9), repeat=2)))[:, :, None]
        ok = evaluate(problem, genes).conflicts == 0
        for (ia, ib), fine in zip(genes[:, :, 0], ok, strict=True):
            dm = MOVES[ib] - MOVES[ia]
            s = np.linspace(0.0, 1.0, 101)[:, None]
            gap = np.linalg.norm(np.asarray(d) + s * dm, axis=1).min()
            if fine:
                assert gap >= 1 / math.sqrt(2) - 1e-9, (d, ia, ib)
                checked += 1
    assert checked > 1000


def test_vehicles_too_slow_for_diagonal_steps_still_get_a_conflict_free_plan():
    """At 2.5 m/s top speed a diagonal step (√2 × cruise) is out of reach: the seeds shift
    drones sideways instead, and the plan keeps every conflict rule."""
    slots = v_slots_fr_m(3, 8.0)
    req = dataclasses.replace(request(slots, 0.3, (25.0, 0.5), (-1.0, 0.0), 3.0), max_speed_m_s=2.5)
    plan = make_plan(req, PlannerParams())
    assert plan.score < 1000.0  # no conflict penalty in the winning rule
    min_pair, min_obs = continuous_check(plan, req)
    assert min_pair >= MIN_SEP
    assert min_obs >= MIN_SEP


def test_the_pass_line_faces_the_swarms_motion_relative_to_the_obstacle():
    # Oncoming (the paper's case): the line is across the route.
    assert pass_direction(np.array([-0.5, 0.0])) == pytest.approx((1.0, 0.0))
    # Drifting along with the swarm while crossing to the right: the swarm passes it as it
    # moves through, so the line runs along the route.
    d = pass_direction(np.array([0.95, 0.6]))
    assert abs(d[0]) < 0.1 and d[1] == pytest.approx(-1.0, abs=0.01)


def test_an_obstacle_drifting_along_with_the_swarm_is_passed_within_the_horizon():
    """It moves at 90 % of the swarm's speed while crossing from the left: a swarm at
    cruise cannot overtake it within the horizon, but it has moved through the formation
    well within it."""
    slots = v_slots_fr_m(5, 8.0)
    slots = slots - slots.mean(axis=0)
    req = request(slots, 0.4, (12.0, -30.0), (1.8, 1.2), 2.0)
    params = PlannerParams()
    plan = make_plan(req, params)
    assert len(plan.waypoints_ne_m[0]) - 1 < params.max_horizon
    min_pair, min_obs = continuous_check(plan, req)
    assert min_pair >= MIN_SEP - 1e-6
    assert min_obs >= MIN_SEP - 1e-6


def test_a_plan_ends_where_the_route_does():
    """An obstacle ahead, drifting along the route at 1.2 m/s: the swarm cannot pass it before
    its goal, 3.5 cells ahead. The plan is 3 steps long (the fourth would cross the goal; it
    used to run the whole horizon, and the swarm flew past its destination and back), no
    vehicle goes further along the route than its slot at the goal, and it keeps clear."""
    slots = v_slots_fr_m(3, 8.0)
    slots = slots - slots.mean(axis=0)
    cell = cell_size_m(MIN_SEP)
    req = dataclasses.replace(
        request(slots, 0.0, (14.0, 0.0), (1.2, 0.0), 2.0), route_remaining_m=3.5 * cell
    )
    assert goal_steps(req) == 3
    plan = make_plan(req, PlannerParams())
    assert len(plan.waypoints_ne_m[0]) - 1 == 3
    along_m = np.array(plan.waypoints_ne_m)[:, :, 0]  # heading 0: forward is north
    assert (along_m <= req.route_remaining_m + slots[:, 0][:, None] + 1e-6).all()
    min_pair, min_obs = continuous_check(plan, req)
    assert min_pair >= MIN_SEP - 1e-6
    assert min_obs >= MIN_SEP - 1e-6
    # Without a route end the same request is planned for the whole horizon.
    unbounded = make_plan(dataclasses.replace(req, route_remaining_m=math.inf), PlannerParams())
    assert len(unbounded.waypoints_ne_m[0]) - 1 > 3


@pytest.mark.parametrize("seed", range(3))
def test_ga_is_close_to_the_exact_optimum_against_a_crossing_obstacle(seed):
    rng = np.random.default_rng(100 + seed)
    frame = GridFrame(np.zeros(2), 0.0, cell_size_m(MIN_SEP), cell_size_m(MIN_SEP) / 2.0, 0.0)
    drones = np.array([[0.0, 0.0], [-5.0, 5.0]]) + rng.normal(0, 0.3, (2, 2))
    obs = np.array([rng.uniform(10, 14), rng.uniform(-14, -10)])
    vel = np.array([rng.uniform(0.5, 1.5), rng.uniform(1.0, 2.0)])
    problem = problem_for(
        drones_ne_m=drones,
        obstacle_ne_m=obs,
        obstacle_vel_ne_m_s=vel,
        obstacle_radius_m=1.5,
        uncertainty_margin_m=0.3,
        frame=frame,
        max_horizon=9,
    )
    assert problem.primary.pass_direction != (1.0, 0.0)
    ga = evolve(problem, GAParams(), seed)
    exact = solve_exact(problem)
    assert exact.rule is not None
    assert exact.fitness <= ga.evaluation.cost[0] + 1e-9
    assert ga.evaluation.cost[0] <= 1.05 * exact.fitness


def test_of_two_equally_good_sides_the_one_with_more_room_wins():
    # One drone heading north, a standing obstacle 20 m ahead, 0.6 m right of its path:
    # shifting a cell left or a cell right then flying on costs the same time, energy and
    # deviation; the clearance tie-breaker prefers the side away from the obstacle.
    cell = cell_size_m(MIN_SEP)
    frame = GridFrame(np.zeros(2), 0.0, cell, cell / 2.0, 0.0)  # 2 m/s
    problem = problem_for(
        drones_ne_m=np.zeros((1, 2)),
        obstacle_ne_m=np.array([20.0, 0.6]),
        frame=frame,
        max_horizon=10,
    )
    straight = np.full((1, problem.horizon), FORWARD, dtype=np.int64)
    left, right = straight.copy(), straight.copy()
    left[:, :1], right[:, :1] = FORWARD_LEFT, FORWARD_RIGHT
    ev = evaluate(problem, np.stack([left, right]))
    assert (ev.conflicts == 0).all()
    assert ev.cost[0] == pytest.approx(ev.cost[1])
    assert ev.fitness[0] < ev.fitness[1]
    assert (ev.tie_break <= problem.weights.clearance).all()
    ga = evolve(problem, GAParams(), 3)
    assert ga.evaluation.cost[0] == pytest.approx(ev.cost[0])
    assert ga.rule[0, 0] in (FORWARD_LEFT, LEFT)


def test_a_drone_out_of_the_obstacles_way_does_not_have_to_pass_it():
    """Two drones: one on the obstacle's line, one far out to the side and three cells behind.
    Only the first is in the way; the highest disturbance comes once it is past, with the
    other still in its formation cell (before, the far drone had to pass the line too)."""
    cell = cell_size_m(MIN_SEP)
    frame = GridFrame(np.zeros(2), 0.0, cell, cell / 2.0, 0.0)
    # Heading north: (north, east) = (forward, right); drone 2 is 6 cells to the right.
    drones = np.array([[0.0, 0.0], [-3.0 * cell, 6.0 * cell]])
    obstacle = np.array([4.0 * cell, 0.0])
    problem = problem_for(
        drones_ne_m=drones,
        obstacle_ne_m=obstacle,
        uncertainty_margin_m=0.3,
        frame=frame,
        max_horizon=12,
    )
    assert problem.primary.must_pass.tolist() == [True, False]
    exact = solve_exact(problem)
    # The far drone flies straight on throughout, and the plan ends before it would have
    # reached the obstacle's line flying straight on (7 + margin cells ahead of it).
    assert (exact.rule[1] == FORWARD).all()
    assert exact.steps < 7
    ga = evolve(problem, GAParams(), 1)
    assert ga.evaluation.steps[0] == exact.steps
    assert ga.evaluation.cost[0] == pytest.approx(exact.fitness)


def test_when_the_grid_puts_nobody_in_the_obstacles_way_everyone_passes_it():
    cell = cell_size_m(MIN_SEP)
    frame = GridFrame(np.zeros(2), 0.0, cell, cell / 2.0, 0.0)
    drones = np.array([[0.0, 0.0], [0.0, 2.0 * cell]])
    obstacle = np.array([5.0 * cell, 9.0 * cell])  # well to the right of both
    problem = problem_for(
        drones_ne_m=drones,
        obstacle_ne_m=obstacle,
        frame=frame,
        max_horizon=12,
    )
    assert problem.primary.must_pass.tolist() == [True, True]


def test_a_drone_whose_timing_does_not_matter_keeps_its_place_instead_of_hovering():
    """Two drones pass a standing obstacle far off their paths; the one two cells behind sets
    the plan's time. The one ahead could hover a step and still be past in time: energy
    counted on the fixed grid made that hover free (and the exact optimum took it, losing a
    cell to catch up later); counted in the formation, keeping its place is what costs
    nothing."""
    cell = cell_size_m(MIN_SEP)
    frame = GridFrame(np.zeros(2), 0.0, cell, cell / 2.0, 0.0)
    drones = np.array([[2.0 * cell, 0.0], [0.0, 2.0 * cell]])
    obstacle = np.array([4.0 * cell, 12.0 * cell])  # well to the right of both
    problem = problem_for(
        drones_ne_m=drones,
        obstacle_ne_m=obstacle,
        frame=frame,
        max_horizon=12,
    )
    exact = solve_exact(problem)
    assert (exact.rule == FORWARD).all()
    assert exact.energy == 0
    ga = evolve(problem, GAParams(), 1)
    assert ga.evaluation.cost[0] == pytest.approx(exact.fitness)
    assert (ga.rule[:, : exact.steps] == FORWARD).all()


def test_plan_clearance_is_short_of_the_tracks_uncertainty_carried_forward():
    """A vehicle flies (0, 0) -> (0, 8) in 4 s past a standing obstacle of radius 1 at
    (10, 8) whose velocity is known to 0.5 m/s. Without the covariance: 10 - 1 = 9 m. At
    2 sigma the margin grows by 1 m per second ahead, so the plan's end (4 s ahead, 10 m from
    the centre) keeps 10 - 1 - 4 = 5 m. With the error carried forward at most 2 s the end
    keeps 10 - 1 - 2 = 7 m (the point before it, 3 s ahead at √104 m: 7.2 m)."""
    plan = PlanMsg(
        sender_id=1, proposer_id=1, epoch=1, score=0.0, t0_s=0.0, step_s=2.0, vehicle_ids=(1,),
        waypoints_ne_m=(((0.0, 0.0), (0.0, 4.0), (0.0, 8.0)),), obstacle_ne_m=(10.0, 8.0),
        obstacle_vel_ne_m_s=(0.0, 0.0), obstacle_radius_m=1.0,
    )  # fmt: skip
    obstacle, still = np.array([10.0, 8.0]), np.zeros(2)
    cov = np.diag([0.0, 0.0, 0.25, 0.25])
    assert plan_clearance_m(
        plan, 1, t_s=0.0, obstacle_ne_m=obstacle, obstacle_vel_ne_m_s=still, obstacle_radius_m=1.0
    ) == pytest.approx(9.0)
    assert plan_clearance_m(
        plan,
        1,
        t_s=0.0,
        obstacle_ne_m=obstacle,
        obstacle_vel_ne_m_s=still,
        obstacle_radius_m=1.0,
        obstacle_cov=cov,
        k_sigma=2.0,
    ) == pytest.approx(5.0)
    capped = plan_clearance_m(
        plan,
        1,
        t_s=0.0,
        obstacle_ne_m=obstacle,
        obstacle_vel_ne_m_s=still,
        obstacle_radius_m=1.0,
        obstacle_cov=cov,
        k_sigma=2.0,
        uncertainty_horizon_s=2.0,
    )
    assert capped == pytest.approx(7.0)


def test_vehicles_too_slow_for_a_diagonal_at_cruise_fly_it_in_a_slow_step():
    """At 2.5 m/s a diagonal cell step at cruise (2.83 m/s) is too fast, a sideways one
    (2 m/s) is not: the step with the diagonal lasts 1.25 cruise steps for the whole swarm
    (2.26 m/s), and neither is a conflict."""
    cell = cell_size_m(MIN_SEP)
    frame = GridFrame(np.zeros(2), 0.0, cell, cell / 2.0, 0.0)  # 2 m/s
    problem = problem_for(
        drones_ne_m=np.zeros((1, 2)),
        obstacle_ne_m=np.array([40.0, 30.0]),
        frame=frame,
        max_speed_m_s=2.5,
        max_horizon=10,
    )
    assert problem.diagonal_allowed and problem.slow_factor == 1.25
    straight = np.full((1, problem.horizon), FORWARD, dtype=np.int64)
    sideways, diagonal = straight.copy(), straight.copy()
    sideways[:, 0], diagonal[:, 0] = RIGHT, FORWARD_RIGHT
    ev = evaluate(problem, np.stack([sideways, diagonal]))
    assert ev.conflicts.tolist() == [0, 0]
    assert step_durations(problem, np.stack([sideways, diagonal]))[:, 0].tolist() == [1.0, 1.25]


def test_cruising_at_top_speed_a_lane_change_costs_the_formation_half_a_cell_not_one():
    """Cruising at the top speed (margin 1.0) nothing flies a diagonal cell step at cruise
    (√2 × cruise): the step with one lasts 1.5 cruise steps for the whole swarm (the diagonal
    at 0.94 × cruise, straight on at 2/3 of it). One lane over by a diagonal then leaves the
    formation half a cell behind its reference; by a step sideways, the one drone a whole
    cell behind it, ground it never makes up at top speed."""
    cell = cell_size_m(MIN_SEP)
    frame = GridFrame(np.zeros(2), 0.0, cell, cell / 2.0, 0.0)  # 2 m/s
    problem = problem_for(
        drones_ne_m=np.zeros((1, 2)),
        obstacle_ne_m=np.array([40.0, 30.0]),
        frame=frame,
        max_speed_m_s=2.0,
        max_horizon=10,
    )
    assert problem.diagonal_allowed and problem.slow_factor == 1.5
    assert problem.recoverable_cells == math.inf  # (build_problem's default: an endless route)
    straight = np.full((1, problem.horizon), FORWARD, dtype=np.int64)
    sideways, diagonal = straight.copy(), straight.copy()
    sideways[:, 0], diagonal[:, 0] = RIGHT, FORWARD_RIGHT
    ev = evaluate(problem, np.stack([straight, sideways, diagonal]))
    assert ev.conflicts.tolist() == [0, 0, 0]
    assert ev.lost_ground_cells.tolist() == pytest.approx([0.0, 1.0, 0.5])
    k = int(ev.steps[0])
    assert ev.elapsed_steps.tolist() == pytest.approx([k, ev.steps[1], ev.steps[2] + 0.5])


def test_cruising_at_top_speed_a_plan_is_conflict_free_never_too_fast_and_loses_little():
    """The paper's V at margin 1.0 (2 m/s cruise and top speed) against an obstacle in the
    way of all three: no segment of the plan is faster than the top speed, it keeps every
    separation, and it leaves the formation less than a cell behind its reference per two
    lanes the widest swerve crosses (by steps sideways, a cell per lane: 3 cells here)."""
    slots = v_slots_fr_m(3, 8.0)
    slots = slots - slots.mean(axis=0)
    heading = 0.3
    req = dataclasses.replace(
        request(slots, heading, (slots[:, 0].max() + 24.0, -0.5), (-1.0, 0.0), 3.0),
        max_speed_m_s=2.0, max_accel_m_s2=2.0, uncertainty_margin_m=4.5,
    )  # fmt: skip
    plan = make_plan(req, PlannerParams())
    assert plan.score < 1000.0  # no conflict penalty in the winning rule
    wps = np.asarray(plan.waypoints_ne_m)  # (n, K + 1, 2)
    speeds = np.linalg.norm(np.diff(wps, axis=1), axis=2) / plan.step_s
    assert speeds.max() <= req.max_speed_m_s + 1e-9
    min_pair, min_obs = continuous_check(plan, req)
    assert min_pair >= MIN_SEP
    assert min_obs >= MIN_SEP
    u = np.array([math.cos(heading), math.sin(heading)])
    across = np.array([-math.sin(heading), math.cos(heading)])
    duration_s = (wps.shape[1] - 1) * plan.step_s
    behind_m = (wps[:, 0] @ u) + req.cruise_speed_m_s * duration_s - (wps[:, -1] @ u)
    cell = cell_size_m(MIN_SEP)
    lanes = np.rint(np.abs((wps[:, -1] - wps[:, 0]) @ across) / cell)
    assert lanes.max() >= 2
    assert behind_m.max() < 0.5 * lanes.max() * cell + 1e-6


@pytest.mark.parametrize("seed", range(3))
def test_ga_is_close_to_the_exact_optimum_cruising_at_top_speed(seed):
    """With slow steps (margin 1.0) and lost ground scored as mission time (no route left
    to make it up), the exact solver's rule costs what it says under the GA's fitness, and
    the GA comes within 5 % of it."""
    rng = np.random.default_rng(200 + seed)
    cell = cell_size_m(MIN_SEP)
    frame = GridFrame(np.zeros(2), 0.0, cell, cell / 2.0, 0.0)
    drones = np.array([[0.0, 0.0], [-5.0, 5.0]]) + rng.normal(0, 0.3, (2, 2))
    obs = np.array([rng.uniform(16, 22), rng.uniform(-3, 3)])
    vel = np.array([rng.uniform(-2, 0), 0.0])
    problem = problem_for(
        drones_ne_m=drones,
        obstacle_ne_m=obs,
        obstacle_vel_ne_m_s=vel,
        obstacle_radius_m=rng.uniform(1, 2.5),
        uncertainty_margin_m=0.3,
        frame=frame,
        max_speed_m_s=2.0,
        max_horizon=8,
        max_accel_m_s2=2.0,
        recoverable_m=0.0,
    )
    assert problem.slow_factor == 1.5 and problem.recoverable_cells == 0.0
    ga = evolve(problem, GAParams(), seed)
    exact, _ = exact_rule_checked(problem)
    assert exact.fitness <= ga.evaluation.cost[0] + 1e-9
    assert ga.evaluation.cost[0] <= 1.05 * exact.fitness


def test_no_plan_turns_sharper_than_the_vehicles_can():
    """At 2 m/s cruise and 2 m/s² a vehicle changes its velocity by at most 4.2 m/s in a
    step (2.12 cells a step): a right-angle corner of diagonal steps (4 m/s) is fine, a
    diagonal step reversed (5.7 m/s) or turned through 135° is a conflict, the first move
    counted from cruise."""
    from flightsw.core.avoidance import MOVES, TURN2

    cell = cell_size_m(MIN_SEP)
    frame = GridFrame(np.zeros(2), 0.0, cell, cell / 2.0, 0.0)
    drones = np.array([[0.0, 0.0], [-5.0, -12.0]])
    problem = problem_for(
        drones_ne_m=drones,
        obstacle_ne_m=np.array([40.0, 0.0]),
        uncertainty_margin_m=0.3,
        frame=frame,
        max_horizon=4,
        max_accel_m_s2=2.0,
    )
    assert problem.max_turn_cells == pytest.approx(2.0 * frame.step_s**2 / cell)
    back_left = int(np.flatnonzero((-MOVES[FORWARD_RIGHT] == MOVES).all(axis=1))[0])
    genes = np.array([[[FORWARD_RIGHT, FORWARD_LEFT, FORWARD, FORWARD], [FORWARD] * 4]])
    assert evaluate(problem, genes).conflicts[0] == 0  # a right-angle corner is fine
    genes[0, 0, 1] = back_left  # the diagonal reversed, then straight on again: two turns
    assert evaluate(problem, genes).conflicts[0] == 2
    genes[0, 0, :2] = [back_left, back_left]  # from cruise into a back diagonal and out
    assert evaluate(problem, genes).conflicts[0] == 2
    assert TURN2[FORWARD_RIGHT, FORWARD_LEFT] == 4


def _boxed_in_v(seed):
    """The V of three at margin 1.0, a 10.6 m obstacle closing head-on at 2.4 m/s from 19 m:
    too close for every plan to be conflict-free within the generation budget."""
    cell = cell_size_m(MIN_SEP, 0.5)
    problem = problem_for(
        drones_ne_m=np.array([[0.0, 4.09], [-5.43, -1.67], [6.14, -2.25]]),
        obstacle_ne_m=np.array([0.02, 18.92]),
        obstacle_vel_ne_m_s=np.array([0.0, -2.4]),
        obstacle_radius_m=10.57,
        uncertainty_margin_m=0.3,
        frame=GridFrame(np.zeros(2), 0.0, cell, cell / 2.0, 0.0),
        max_speed_m_s=2.0,
        max_horizon=24,
        max_accel_m_s2=2.0,
        recoverable_m=0.0,
    )
    return problem, seed


def test_with_conflicts_left_at_the_budget_the_ga_searches_on_and_ends_better():
    problem, seed = _boxed_in_v(786)
    budget_only = evolve(problem, GAParams(rescue_generations=0), seed)
    searched_on = evolve(problem, GAParams(), seed)
    assert budget_only.generations == GAParams().generations
    assert budget_only.evaluation.conflicts[0] > 0
    assert searched_on.generations > budget_only.generations
    assert searched_on.evaluation.conflicts[0] < budget_only.evaluation.conflicts[0]
    assert searched_on.evaluation.fitness[0] < budget_only.evaluation.fitness[0]
    # The first generations are the same search.
    assert searched_on.best_fitness[: budget_only.generations + 1] == budget_only.best_fitness


def test_a_search_that_ends_conflict_free_is_not_changed_by_the_rescue():
    slots = v_slots_fr_m(3, 8.0)
    slots = slots - slots.mean(axis=0)
    req = request(slots, 0.3, (slots[:, 0].max() + 30.0, -1.0), (-1.0, 0.0), 3.0, seed=4)
    params = PlannerParams()
    plain = dataclasses.replace(params, ga=GAParams(rescue_generations=0))
    assert make_plan(req, params) == make_plan(req, plain)


def test_a_large_swarms_climbing_neighbourhood_is_sampled_within_its_move_budget():
    from flightsw.core.ga import _neighbourhood_moves, _neighbours, _shift_bank

    H = 24
    bank = _shift_bank(H, 9, True, (2, 8, 3, 7))  # a 9 m obstacle's widest bank, 4 lane moves
    eight = np.full((8, H), 1)
    assert _neighbourhood_moves(eight, bank) <= GAParams().climb_genes, "8 drones: all"
    rule = np.random.default_rng(3).integers(0, 9, (32, H))
    assert _neighbourhood_moves(rule, bank) > GAParams().climb_genes
    near = _neighbours(rule, bank, (np.random.default_rng(1), 100))
    assert 0 < len(near) <= 100
    changed_drones = (near != rule[None]).any(axis=2).sum(axis=1)
    assert set(changed_drones.tolist()) == {1}, "each a change of one drone's rule"
    small, small_bank = rule[:2, :4], bank[:5, :4]
    full = {r.tobytes() for r in _neighbours(small, small_bank)}
    sample = _neighbours(small, small_bank, (np.random.default_rng(2), 10))
    assert 0 < len(sample) <= 10 and {r.tobytes() for r in sample} <= full


# Several obstacles at once.


def still(ne_m, radius_m=3.0, margin_m=0.5):
    return ObstacleEstimate(
        ne_m=(float(ne_m[0]), float(ne_m[1])), vel_ne_m_s=(0.0, 0.0), radius_m=radius_m,
        uncertainty_margin_m=margin_m,
    )  # fmt: skip


def test_a_plan_keeps_clear_of_every_obstacle_of_its_request():
    """A V flying north meets an obstacle on its route; a second one stands where the way
    round the first, planned alone, would take its left wing. Planned for both, every drone
    keeps the separation from both."""
    slots = v_slots_fr_m(3, 8.0)
    slots = slots - slots.mean(axis=0)
    alone = request(slots, 0.0, (30.0, 0.5), (0.0, 0.0), 3.0, seed=3)
    second = still((44.0, -10.0))
    both = dataclasses.replace(alone, more_obstacles=(second,))
    plan_alone = make_plan(alone, PlannerParams())
    _, from_second = continuous_check(plan_alone, dataclasses.replace(
        alone, obstacle_ne_m=second.ne_m, obstacle_radius_m=second.radius_m))  # fmt: skip
    assert from_second < MIN_SEP, "the test's second obstacle is in the lone plan's way"
    plan = make_plan(both, PlannerParams())
    assert plan.more_obstacles == (second,)
    min_pair, min_obs = continuous_check(plan, both)
    assert min_pair >= MIN_SEP - 1e-6
    assert min_obs >= MIN_SEP - 1e-6


def test_an_obstacle_in_no_ones_way_changes_nothing_it_does_not_have_to():
    """A second obstacle far to the side of the route is kept clear of but is nobody's to
    pass: the plan is the one made without it."""
    slots = v_slots_fr_m(3, 8.0)
    slots = slots - slots.mean(axis=0)
    alone = request(slots, 0.0, (30.0, 0.5), (0.0, 0.0), 3.0, seed=3)
    far = dataclasses.replace(alone, more_obstacles=(still((30.0, 60.0)),))
    frame = GridFrame(np.zeros(2), 0.0, cell_size_m(MIN_SEP), cell_size_m(MIN_SEP) / 2.0, 10.0)
    problem = build_problem(
        drones_ne_m=np.asarray(far.vehicles_ne_m), obstacles=far.obstacles(), frame=frame,
        min_separation_m=MIN_SEP, max_speed_m_s=4.0,
    )  # fmt: skip
    assert problem.primary.must_pass.any()
    assert not problem.obstacles[1].must_pass.any()
    assert (
        make_plan(far, PlannerParams()).waypoints_ne_m
        == make_plan(alone, PlannerParams()).waypoints_ne_m
    )


def test_the_highest_disturbance_waits_for_every_obstacle_in_the_way():
    """Two drones abreast, each with an obstacle of its own ahead, the second further on:
    a step at which the first is past its obstacle but the second not past its own is not
    the highest disturbance."""
    frame = GridFrame(np.zeros(2), 0.0, cell_size_m(MIN_SEP), 1.0, 0.0)
    cell = frame.cell_m
    drones = np.array([[0.0, -2 * cell], [0.0, 2 * cell]])
    problem = build_problem(
        drones_ne_m=drones,
        obstacles=[still((4 * cell, -2 * cell), 1.0, 0.0), still((8 * cell, 2 * cell), 1.0, 0.0)],
        frame=frame, min_separation_m=MIN_SEP, max_speed_m_s=4.0, max_horizon=20,
    )  # fmt: skip
    assert problem.primary.must_pass.tolist() == [True, False]
    assert problem.obstacles[1].must_pass.tolist() == [False, True]
    # Straight on (through both obstacles: the conflicts are not what this is about).
    pos = trajectories(problem, np.full((1, 2, problem.horizon), FORWARD))
    done = done_at(problem, pos, np.arange(problem.horizon + 1))[0]
    first = int(done.argmax())
    margin = (1.0 + MIN_SEP) / cell
    assert done.any()
    assert pos[0, 1, first, 0] > 8 + margin  # the second drone is past the far obstacle
    assert pos[0, 1, first - 1, 0] <= 8 + margin
    assert problem.horizon >= first


@pytest.mark.parametrize("seed", [1, 2])
def test_the_exact_solver_and_the_ga_agree_on_two_obstacles(seed):
    """Two drones, two moving obstacles: the exact rule is conflict-free under the GA's own
    fitness, and the GA's best is within 5 % of it."""
    rng = np.random.default_rng(50 + seed)
    frame = GridFrame(np.zeros(2), 0.0, cell_size_m(MIN_SEP), cell_size_m(MIN_SEP) / 2.0, 0.0)
    drones = np.array([[0.0, 0.0], [-5.0, 5.0]]) + rng.normal(0, 0.3, (2, 2))
    obstacles = [
        ObstacleEstimate(
            ne_m=(float(rng.uniform(16, 22)), float(rng.uniform(-3, 3)) + side),
            vel_ne_m_s=(float(rng.uniform(-1.5, 0)), 0.0), radius_m=float(rng.uniform(1, 2)),
            uncertainty_margin_m=0.3,
        )
        for side in (-6.0, 8.0)
    ]  # fmt: skip
    problem = build_problem(
        drones_ne_m=drones, obstacles=obstacles, frame=frame, min_separation_m=MIN_SEP,
        max_speed_m_s=4.0, max_horizon=9,
    )  # fmt: skip
    assert len(problem.obstacles) == 2
    exact, _ = exact_rule_checked(problem)
    ga = evolve(problem, GAParams(), seed)
    assert exact.fitness <= ga.evaluation.cost[0] + 1e-9
    assert ga.evaluation.cost[0] <= 1.05 * exact.fitness


@pytest.mark.parametrize(("drones", "patience"), [(8, GAParams().patience), (12, 4)])
def test_a_large_swarm_stops_searching_sooner_once_nothing_improves(drones, patience):
    """From ``many_drones`` on a generation costs several of a small swarm's and the seeds
    give the plan: the search stops after ``patience_many`` generations without a better
    candidate instead of ``patience``."""
    assert GAParams().many_drones == 12 and GAParams().patience_many == 4
    slots = v2_slots_fr_m(drones, 8.0)
    cell = cell_size_m(MIN_SEP)
    frame = GridFrame(np.zeros(2), 0.0, cell, cell / 2.0, 0.0)
    ahead = fr_to_ne(np.array([slots[:, 0].max() + 25.0, 0.0]), 0.0)  # 3 m, on the route
    problem = problem_for(fr_to_ne(slots, 0.0), ahead, frame, obstacle_radius_m=3.0)
    assert problem.obstacles[0].must_pass_mask(drones).any()  # in the way
    res = evolve(problem, GAParams(), 1)
    assert res.evaluation.conflicts[0] == 0
    h = res.best_fitness
    last_better = max((g for g in range(1, len(h)) if h[g] < h[g - 1] - 1e-9), default=0)
    assert res.generations == last_better + patience


def test_a_fast_obstacle_passing_between_a_steps_ends_and_middle_is_a_conflict():
    """Drone and obstacle both move straight within a step: the offset between them moves on
    a line, and its closest point counts, not only the ends and the middle (an obstacle at
    3 m/s moves 5 m in a step of the 3.5 m grid)."""
    start, end = np.array([-2.0, 1.0]), np.array([6.0, 1.0])  # closest at a quarter: (0, 1)
    samples = [start, 0.5 * (start + end), end]
    assert min(float(s @ s) for s in samples) == 5.0  # ends and middle: clear of 1.5 m
    assert closest_in_step_d2(start, end) == pytest.approx(1.0)  # inside 1.5 m
    rng = np.random.default_rng(5)
    a, b = rng.normal(0, 5, (200, 2)), rng.normal(0, 5, (200, 2))
    tau = np.linspace(0.0, 1.0, 2001)[:, None, None]
    sampled = (((1 - tau) * a + tau * b) ** 2).sum(axis=2).min(axis=0)
    exact = closest_in_step_d2(a, b)
    assert (exact <= sampled + 1e-12).all() and np.allclose(exact, sampled, atol=1e-3)
