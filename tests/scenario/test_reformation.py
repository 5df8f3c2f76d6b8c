"""Re-formation in whole missions: the dedicated-leader baseline waits for its leader; a
leader left behind the wing hands over the apex while avoiding (the paper's §3)."""

import itertools

import msgspec
import numpy as np
import pytest

import sitl.fastsim
from flightsw.core.agent import Mission
from flightsw.core.avoidance import MOVES, build_problem, cell_size_m, evaluate
from flightsw.core.planner import make_plan, request_frame
from flightsw.flightlog import read_flight_log
from flightsw.scenario_file import load_scenario
from sitl.encounters import obstacle_config, on_route
from sitl.fastsim import FastSimOptions, run_fast
from sitl.log_metrics import leader_switches
from tests.conftest import SCENARIOS
from tests.scenario.flights import fly

CATCH_UP_OVERSHOOT_M = 2.0
"""How far a vehicle catching up with its slot may overshoot it."""


def scenario(name):
    return load_scenario(SCENARIOS / f"{name}.toml")


def _followers_ahead_m(result, mission):
    """``(T, n - 1)``: how far each follower is ahead (along the route) of its slot
    relative to the leader's actual position."""
    along = result.series.pos_ned_m[:, :, :2] @ mission.route.direction_ne
    forward = mission.slots_fr_m[: mission.size, 0]
    return along[:, 1:] - (along[:, :1] + (forward[1:] - forward[0]))


@pytest.mark.parametrize("name", ["paper_v3", pytest.param("paper_v8", marks=pytest.mark.slow)])
def test_the_unique_baseline_really_waits_for_its_leader(name):
    s = scenario(name)
    unique = fly(s.with_method("unique"))
    cpsr = fly(s).metrics
    m = unique.metrics
    assert m.completed and m.collisions == 0
    assert m.min_separation_m >= s.swarm.min_separation_m
    assert m.leader_changes == 0
    assert (unique.series.leader_id[unique.series.t_s >= m.depart_time_s] == 1).all()
    # The swarm waits for its leader: it arrives later than with re-formation ...
    assert m.mission_time_s > cpsr.mission_time_s + 2.0
    # ... and after the plan, while the leader makes its way back to the route line, no
    # follower runs further ahead of its slot relative to the leader than the plan left it
    # (the swarm's plan may leave one up to a grid cell off), but for the overshoot of a
    # vehicle catching up with its slot.
    mission = Mission.from_scenario(s)
    t, phases = unique.series.t_s, unique.series.phase
    after_plan = (t >= m.highest_disturbance_s) & ~(phases == "avoid").any(axis=1)
    assert after_plan.sum() > 100
    ahead = _followers_ahead_m(unique, mission)[after_plan]
    assert ahead.max() <= max(ahead[0].max(), 0.0) + CATCH_UP_OVERSHOOT_M
    assert ahead.max() <= cell_size_m(s.swarm.min_separation_m, s.method.cell_margin_m) + 0.1


def at_top_speed(s):
    """The scenario with its vehicles cruising at their top speed (speed margin 1.0)."""
    swarm = msgspec.structs.replace(s.swarm, max_speed_m_s=s.swarm.cruise_speed_m_s)
    return msgspec.structs.replace(s, swarm=swarm)


def test_cruising_at_top_speed_the_swarm_re_forms_on_a_reference_that_gives_way():
    """At margin 1.0 no vehicle makes up the ground its swerve cost. The swarm used to chase
    slots 12-14 m ahead of it in re-formation from the plan's end to the goal, 128 s, and
    never re-formed (``reform_time_s`` None); now the reference gives up what the rearmost
    vehicle cannot make up, the formation is restored within a minute of the detection and
    flown on to the goal, and the swerve costs less than 3 % of the mission time."""
    s = at_top_speed(scenario("paper_v3"))
    result = fly(s)
    m, series = result.metrics, result.series
    assert m.completed and m.collisions == 0
    assert m.min_separation_m >= s.swarm.min_separation_m
    assert m.min_obstacle_clearance_m >= s.swarm.min_separation_m
    assert (series.phase == "reform").any()
    assert m.reform_time_s is not None and m.reform_time_s < 60.0
    restored = m.first_detection_s + m.reform_time_s
    after = series.t_s > restored
    assert not np.isin(series.phase[after], ["avoid", "reform"]).any()
    assert np.nanmax(series.d_rms_m[after]) < 1.0  # the formation, restored, stays so
    no_obstacle = fly(s.without_obstacles()).metrics
    assert m.mission_time_s <= 1.03 * no_obstacle.mission_time_s


# --- a plan that leaves the leader behind the wing -----------------------------------------


def _rules_to(start, end, steps):
    """Every move sequence ``(R, steps)`` from cell ``start`` to cell ``end``."""
    seqs = np.array(list(itertools.product(range(len(MOVES)), repeat=steps)))
    ends = MOVES[seqs].sum(axis=1) + np.asarray(start)
    return seqs[(ends == np.asarray(end)).all(axis=1)]


def yielding_planner(request, params, clock=None):
    """The GA's plan, with UAV1 and UAV2 re-planned (exhaustively, same grid, same scores)
    so that UAV1 ends outboard of UAV2, abreast of it: the paper's picture of a leader slowed
    down by its swerve while UAV2 keeps going. Every other vehicle keeps its GA rule."""
    plan = make_plan(request, params, clock)
    frame = request_frame(request)
    problem = build_problem(
        drones_ne_m=np.asarray(request.vehicles_ne_m, dtype=float),
        obstacles=request.obstacles(),
        frame=frame,
        min_separation_m=request.min_separation_m,
        max_speed_m_s=request.max_speed_m_s,
        max_horizon=params.max_horizon,
    )
    cells = np.rint(frame.to_cells(np.asarray(plan.waypoints_ne_m))).astype(int)
    steps = cells.shape[1] - 1
    ids = list(request.vehicle_ids)
    if steps > 6 or 1 not in ids or 2 not in ids:
        return plan
    lead, wing = ids.index(1), ids.index(2)
    code = {tuple(m): k for k, m in enumerate(MOVES.tolist())}
    ga = np.full((problem.n, problem.horizon), 1)
    for i in range(problem.n):
        ga[i, :steps] = [code[tuple(d)] for d in np.diff(cells[i], axis=0).tolist()]
    end = cells[wing, -1]
    side = 1 if end[1] >= cells[lead, 0, 1] else -1
    leads = _rules_to(cells[lead, 0], end + np.array([0, side]), steps)
    wings = np.concatenate(
        [_rules_to(cells[wing, 0], end - np.array([0, k * side]), steps) for k in (0, 1)]
    )
    genes = np.repeat(ga[None], len(leads) * len(wings), axis=0)
    genes[:, lead, :steps] = np.repeat(leads, len(wings), axis=0)
    genes[:, wing, :steps] = np.tile(wings, (len(leads), 1))
    ev = evaluate(problem, genes)
    ok = (ev.conflicts == 0) & ev.passed & (ev.steps <= steps)
    if not ok.any():
        return plan
    best = int(np.flatnonzero(ok)[np.argmin(ev.fitness[ok])])
    k = int(ev.steps[best])
    moved = problem.start_cells[:, None, :] + np.cumsum(MOVES[genes[best, :, :k]], axis=1)
    path = np.concatenate([problem.start_cells[:, None, :], moved], axis=1)
    ne = frame.to_ne_m(path)
    waypoints = tuple(tuple((float(p[0]), float(p[1])) for p in row) for row in ne)
    return msgspec.structs.replace(plan, waypoints_ne_m=waypoints, score=float(ev.fitness[best]))


@pytest.mark.slow
def test_a_leader_left_behind_by_its_swerve_hands_over_to_uav2(monkeypatch):
    monkeypatch.setattr(sitl.fastsim, "make_plan", yielding_planner)
    # The yielding moves are laid out on the grid of 4.2 m cells (1 m tracking margin); on
    # 3.5 m cells the same moves leave UAV1 too little behind to lose the apex.
    base = scenario("paper_v3")
    s = msgspec.structs.replace(
        base, method=msgspec.structs.replace(base.method, cell_margin_m=1.0)
    )
    result = run_fast(s)  # a patched planner: not a shared flight
    m, series = result.metrics, result.series
    assert m.completed and m.collisions == 0
    assert m.min_separation_m >= s.swarm.min_separation_m
    assert m.plan_disagreements == 0
    assert m.leader_changes == 1
    changed = np.flatnonzero(np.diff(series.leader_id) != 0)
    changed = changed[series.leader_id[changed] != 0]
    t_change = series.t_s[changed[-1] + 1]
    assert series.leader_id[-1] == 2
    # UAV2 takes over while avoiding (before the highest disturbance) ...
    assert m.threat_s < t_change <= m.highest_disturbance_s + 1.0
    # ... and UAV1 flies UAV2's slot to the goal.
    final = series.pos_ned_m[-1, :, :2]
    nearest = np.linalg.norm(final[:, None] - series.goal_slots_ne_m[None], axis=2).argmin(axis=1)
    assert nearest.tolist() == [1, 0, 2]
    no_obstacle = run_fast(s.without_obstacles()).metrics
    assert m.mission_time_s <= 1.05 * no_obstacle.mission_time_s


# --- seeded random encounters that the dedicated-leader baseline once failed ----------------


def _encounter(size, obstacle_ne_m, obstacle_vel_ne_m_s, radius_m, seed):
    """A V of ``size`` on a 140 m route east with one obstacle (a draw of
    ``tools/variants.py``, seed 2024), flown by the unique baseline."""
    obstacle = obstacle_config(obstacle_ne_m, obstacle_vel_ne_m_s, radius_m)
    return on_route(
        scenario("paper_v3"), 140.0, [obstacle], time_limit_s=220.0, name=f"encounter_{size}",
        size=size,
    ).with_method("unique", seed=seed)  # fmt: skip


def test_unique_does_not_wait_in_the_way_of_an_obstacle_that_follows_the_swarm():
    """The obstacle comes from behind the swarm's left and follows it at 1.5 m/s; after the
    plan the leader may not stop the swarm in its way to wait for itself."""
    s = _encounter(  # variant 25
        3, (-48.78895621075296, 28.42455357758191), (0.9838250258578166, 1.1704926848775443),
        4.168765612028679, seed=26,
    )  # fmt: skip
    m = fly(s).metrics
    assert m.completed and m.collisions == 0 and m.leader_changes == 0
    assert m.min_obstacle_clearance_m >= s.swarm.min_separation_m
    assert m.min_separation_m >= s.swarm.min_separation_m


@pytest.mark.slow
def test_unique_leader_of_an_even_v_resumes_the_route():
    """In a V of eight the apex is off the centroid's line: the leader waits until it is
    back on its own slot's line, then the swarm goes on to the goal."""
    s = _encounter(  # variant 2
        8, (69.36086204052135, 126.09581890222867), (-1.3115538839048373, -1.1830317807765944),
        2.7982344584467547, seed=3,
    )  # fmt: skip
    result = fly(s)
    m = result.metrics
    assert m.completed and m.collisions == 0 and m.leader_changes == 0
    # The leader (vehicle 1, on the route line) swerved off it, and the swarm still arrives
    # within 20 s of the undisturbed flight (it may make up the wait on the way).
    assert np.abs(result.series.pos_ned_m[:, 0, 0]).max() > 2.0
    no_obstacle = fly(s.without_obstacles()).metrics
    assert no_obstacle.mission_time_s <= m.mission_time_s < no_obstacle.mission_time_s + 20.0


@pytest.mark.parametrize("name", ["handover_v3", "handover_echelon_v3"])
def test_a_leader_that_has_to_wait_hands_the_apex_to_its_wing(tmp_path, name):
    """The shipped hand-over scenarios: the apex waits for the crossing obstacle, UAV2 takes
    over; every agent sees the same change within 0.5 s and UAV1 flies a wing to the goal."""
    s = scenario(name)
    result = run_fast(s, FastSimOptions(log_dir=tmp_path))
    m = result.metrics
    assert m.completed and m.collisions == 0 and m.leader_changes == 1
    flights = {p.name: read_flight_log(p) for p in sorted(tmp_path.glob("*.mcap"))}
    assert len(flights) == 3
    switches = [leader_switches(f) for f in flights.values()]
    assert all([leader for _, leader in sw] == [2] for sw in switches), switches
    seen_s = [sw[0][0] for sw in switches]
    assert max(seen_s) - min(seen_s) <= 0.5
    uav1 = next(f for f in flights.values() if f.header.vehicle_id == 1)
    assert uav1.diagnostics[-1].slot != 0
    assert int(result.series.leader_id[-1]) == 2
