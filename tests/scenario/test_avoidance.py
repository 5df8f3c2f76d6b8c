"""Avoidance in whole missions: one plan, no collisions, under loss and with a vehicle lost."""

import msgspec
import numpy as np
import pytest

from flightsw.core.config import ObstacleConfig
from flightsw.overrides import apply_overrides
from flightsw.scenario_file import load_scenario
from sitl.fastsim import FastSimOptions, run_fast
from tests.conftest import SCENARIOS
from tests.scenario.flights import fly


def scenario(name, **bus):
    s = load_scenario(SCENARIOS / f"{name}.toml")
    if bus:
        b = msgspec.structs.replace(s.sim.bus, **bus)
        s = msgspec.structs.replace(s, sim=msgspec.structs.replace(s.sim, bus=b))
    return s


def assert_safe(m, s):
    assert m.completed
    assert m.collisions == 0
    assert m.min_separation_m >= s.swarm.min_separation_m
    assert m.min_obstacle_clearance_m >= s.swarm.min_separation_m


@pytest.mark.parametrize("name", ["paper_v3", "paper_v8"])
def test_paper_scenarios_avoid_with_one_plan(name):
    s = scenario(name)
    m = fly(s).metrics
    assert_safe(m, s)
    assert m.plan_epochs >= 1 and m.plan_disagreements == 0
    assert len(m.plan_latency_ms) >= s.swarm.size  # every vehicle proposed
    assert m.threat_s < m.highest_disturbance_s
    # Back in formation sooner after detection than the paper's 56 s (3 drones) / 85 s (8).
    assert m.reform_time_s is not None
    assert m.reform_time_s < {"paper_v3": 56.0, "paper_v8": 85.0}[name]


@pytest.mark.parametrize("name", ["paper_v3", "paper_v8"])
def test_lossy_late_bus_still_one_plan_and_safe(name):
    s = scenario(name, loss=0.2, latency_s=0.1)
    m = fly(s).metrics
    assert m.messages_lost > 0
    assert_safe(m, s)
    assert m.plan_disagreements == 0


def test_the_others_still_avoid_when_the_proposer_is_lost():
    s = scenario("paper_v3")
    proposer = fly(s).metrics.plan_proposers[0]
    m = run_fast(s, FastSimOptions(remove_at_threat=proposer)).metrics
    assert m.collisions == 0
    assert m.min_obstacle_clearance_m >= s.swarm.min_separation_m
    assert m.plan_epochs >= 1 and m.plan_disagreements == 0
    assert proposer not in m.plan_proposers, "the plan flown is another vehicle's"


def test_with_the_one_proposer_lost_a_reserve_plans_half_a_second_later():
    # Only vehicle 1 proposes; it falls silent as the threat is raised. It stays "live"
    # for the peer timeout (1 s), so vehicles 2 and 3 plan as reserves, after reserve_wait_s.
    s = apply_overrides(scenario("paper_v3"), ["method.proposers=1"])

    def avoiding_from_s(result):
        phases = result.series.phase
        return next(result.series.t_s[i] for i in range(len(phases)) if "avoid" in phases[i])

    alone = fly(s)
    assert alone.metrics.plan_proposers == [1] and len(alone.metrics.plan_latency_ms) == 1
    lost = run_fast(s, FastSimOptions(remove_at_threat=1))
    m = lost.metrics
    assert_safe(m, s)
    assert m.plan_epochs >= 1 and m.plan_disagreements == 0
    assert set(m.plan_proposers) <= {2, 3}
    delay_s = avoiding_from_s(lost) - avoiding_from_s(alone)
    assert 0.45 <= delay_s <= 0.65, delay_s


def test_an_obstacle_that_turns_mid_plan_triggers_a_new_plan():
    s = scenario("paper_v3")
    # The plan is made by about 32 s; at 34 s the obstacle turns at 3 m/s across the route,
    # into the path the swarm chose: toward the side UAV1 has taken by 40 s on the obstacle
    # that does not turn.
    straight = fly(s).series
    at = int(np.searchsorted(straight.t_s, 40.0))
    side = np.sign(straight.pos_ned_m[at, 0, 0] - straight.obstacles_ne_m[at, 0, 0])
    assert side != 0.0
    turning = msgspec.structs.replace(
        s.obstacles[0], change_at_s=34.0, velocity_after_ne_m_s=[3.0 * float(side), 0.0]
    )
    s = msgspec.structs.replace(s, obstacles=[turning])
    m = fly(s).metrics
    assert m.plan_epochs >= 2
    assert m.plan_disagreements == 0
    assert_safe(m, s)


def test_the_leader_lost_in_cruise_holds_and_the_others_fill_the_apex_clear_of_it():
    lost = 1
    s = scenario("demo_v3").without_obstacles()
    r = run_fast(s, FastSimOptions(remove_at_s=(lost, 15.0)))
    m = r.metrics
    assert m.completed and m.collisions == 0
    assert m.min_separation_to_lost_m >= s.swarm.min_separation_m
    after = r.series.leader_id[r.series.t_s > 20.0]
    assert lost not in set(after.tolist()) and (after > 0).all()  # the apex is held


def test_a_plan_made_on_a_poor_velocity_estimate_is_replaced_in_time():
    """A large, fast obstacle head-on (6 m, 3 m/s, 4 m right of the route): the first plan is
    made while the track still has it drifting right at 0.5 m/s; a moment later the track has
    it straight. Judged by the safety distance to the track's mean alone, that plan stayed
    "safe" until too late to replace it (the next plans came with conflicts and a drone passed
    1.5 m from the obstacle's edge); judged with the track's uncertainty, as danger zones are,
    it is replaced within 0.1 s."""
    base = scenario("paper_v3")
    obstacle = msgspec.structs.replace(
        base.obstacles[0], start_ne_m=[-4.0, 85.5 + 90.0], velocity_ne_m_s=[0.0, -3.0],
        radius_m=6.0,
    )  # fmt: skip
    mission = msgspec.structs.replace(base.mission, goal_ne_m=[0.0, 150.0])
    s = msgspec.structs.replace(base, mission=mission, obstacles=[obstacle]).with_method(
        "cpsr", seed=2
    )
    m = fly(s).metrics
    assert_safe(m, s)
    assert m.plan_epochs <= 3


def test_an_obstacle_the_swarm_cannot_pass_before_its_goal_does_not_carry_it_past():
    """A V of twelve; a 5.7 m obstacle comes from behind its right wing and drifts along
    with it (1.35 m/s east, 1.04 m/s north: variant 13 of ``tools/variants.py --seed 7``).
    The plans made near the goal used to run their whole horizon: vehicles flew up to 46 m
    further past the goal than they stand when they arrive, and the mission took 1.65 times
    the undisturbed one. Plans now end at the goal."""
    base = scenario("paper_v3")
    swarm = msgspec.structs.replace(base.swarm, size=12)
    mission = msgspec.structs.replace(base.mission, goal_ne_m=[0.0, 140.0], time_limit_s=220.0)
    obstacle = msgspec.structs.replace(
        base.obstacles[0], start_ne_m=[-73.06988633733738, 20.828875031627263],
        velocity_ne_m_s=[1.0436473749570774, 1.3535210835752467], radius_m=5.724740855724898,
    )  # fmt: skip
    s = msgspec.structs.replace(
        base, swarm=swarm, mission=mission, obstacles=[obstacle]
    ).with_method("cpsr", seed=14)
    # Three proposers, as the README advises for a swarm this size on one computer: what is
    # tested is where plans end, not whose plan wins, and the flight takes half the time.
    s = msgspec.structs.replace(s, method=msgspec.structs.replace(s.method, proposers=3))
    result = fly(s)
    m = result.metrics
    assert_safe(m, s)
    undisturbed = fly(s.without_obstacles())
    beyond_m = result.series.pos_ned_m[:, :, 1].max() - 140.0
    normal_m = undisturbed.series.pos_ned_m[:, :, 1].max() - 140.0
    assert beyond_m <= normal_m + 4.0
    assert m.mission_time_s <= 1.15 * undisturbed.metrics.mission_time_s


@pytest.mark.parametrize("north_m", [-1.0, 4.0])
def test_an_obstacle_met_at_the_goal_is_kept_clear_of(north_m):
    """A 3 m obstacle head-on at 1 m/s reaches the goal line as the swarm arrives: the last
    plan ends at the goal, not passed, and the vehicles take their goal slots with the
    safety filter keeping them clear while it goes through."""
    base = scenario("paper_v3")
    obstacle = msgspec.structs.replace(
        base.obstacles[0], start_ne_m=[north_m, 153.0], velocity_ne_m_s=[0.0, -1.0]
    )
    mission = msgspec.structs.replace(base.mission, goal_ne_m=[0.0, 100.0])
    s = msgspec.structs.replace(base, mission=mission, obstacles=[obstacle])
    m = fly(s).metrics
    assert_safe(m, s)
    # The obstacle takes 10 s to go through a goal slot (3 m radius and 2 m separation each
    # side, at 1 m/s): the swarm waits for it at most that and 2 s.
    assert m.mission_time_s <= fly(s.without_obstacles()).metrics.mission_time_s + 12.0


def test_an_obstacle_overtaking_at_the_vehicles_top_speed_is_kept_clear_of():
    """A 1 m obstacle overtakes the V from behind its right at 4 m/s (its maximum speed),
    30° off the route (``tools/leader_changes.py --heading-deg 120``, seed 2). The plans
    reversed a diagonal step, which the vehicles cannot fly at 2 m/s²: the leader
    overshot its plan by 7 m and passed 1.97 m from the obstacle's edge. No plan turns
    sharper than the vehicles can any more."""
    base = scenario("paper_v3")
    obstacle = msgspec.structs.replace(
        base.obstacles[0], start_ne_m=[-121.53223166441624, -4.999999999999986],
        velocity_ne_m_s=[3.464101615137755, 1.9999999999999991], radius_m=1.0,
    )  # fmt: skip
    mission = msgspec.structs.replace(base.mission, goal_ne_m=[0.0, 150.0])
    s = msgspec.structs.replace(base, mission=mission, obstacles=[obstacle]).with_method(
        "cpsr", seed=2
    )
    assert_safe(fly(s).metrics, s)


@pytest.mark.parametrize("seed", [1, 2])
def test_an_obstacle_too_fast_to_clear_in_full_gets_its_best_plan_flown(seed):
    """paper_v3 at speed margin 1.0 (top speed = cruise = 2 m/s) meets a 6 m obstacle
    head-on at 3 m/s, seen 25 m out: about 4.5 s to impact, and the apex would need 8.5 m
    aside. No plan keeps the safety distance; the best one is flown, not replaced every tick
    by another that starts a commit delay later (which kept every plan from starting while
    the obstacle closed in, and the apex, backing away at its top speed, was overrun), and
    the safety filter takes the apex across the obstacle's course: no contact."""
    obstacle = ObstacleConfig(start_ne_m=[0.0, 175.5], velocity_ne_m_s=[0.0, -3.0], radius_m=6.0)
    s = msgspec.structs.replace(
        scenario("paper_v3").with_method("cpsr", seed=seed), obstacles=[obstacle]
    )
    s = apply_overrides(s, ["swarm.max_speed_m_s=2.0", "mission.goal_ne_m=[0.0, 150.0]"])
    m = fly(s).metrics
    assert m.completed
    assert 1 <= m.plan_epochs <= 6
    assert m.min_obstacle_clearance_m > 1.0
    assert m.min_separation_m >= s.swarm.min_separation_m


@pytest.mark.parametrize("name", ["converging_v3", "static_and_moving_v3", "stream_v3"])
def test_several_obstacles_are_planned_around_together(name):
    """Two obstacles converging from either side, a static one on the route with a moving
    one beyond it, a crossing stream of three: each plan keeps clear of every obstacle seen,
    so the swarm needs no more plans than there are obstacles. (Planning around the most
    urgent one only, the swarm threw away 17, 24 and 57 plans here, each unsafe against
    another obstacle the moment it was made.)"""
    s = scenario(name)
    m = fly(s).metrics
    assert_safe(m, s)
    assert m.highest_disturbance_s is not None
    assert 1 <= m.plan_epochs <= len(s.obstacles)


def test_an_obstacle_seen_while_a_short_plan_is_in_force_is_planned_for_at_once():
    """Encounter 18 of the multi-obstacle family: a plan of one step for a small obstacle
    drifting along with the swarm is in force when a second one, coming the other way, is
    raised as a threat 4.8 s before impact. That plan's path is safe as far as it goes, so
    waiting for it to end left 2.5 s unused and a drone passed 1.86 m from the second
    obstacle; planned for at once, 4.4 m."""
    from sitl.encounters import draw_encounters, load_family

    family = load_family(SCENARIOS.parent / "families" / "multi_obstacle.toml")
    s = draw_encounters(family, 19)[18][0]
    m = fly(s).metrics
    assert_safe(m, s)
