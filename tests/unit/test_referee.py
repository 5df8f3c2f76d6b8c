"""The referee counts what happened, from ground truth."""

import numpy as np
import pytest

from flightsw.core.agent import Mission
from flightsw.scenario_file import load_scenario
from sitl.referee import Referee
from tests.conftest import SCENARIOS


@pytest.fixture
def mission():
    return Mission.from_scenario(load_scenario(SCENARIOS / "demo_v3.toml"))


def observe(ref, t, ne, obstacles=None, radii=None, leader=1):
    obstacles = np.zeros((0, 2)) if obstacles is None else obstacles
    radii = np.zeros(0) if radii is None else radii
    pos = np.column_stack([ne, np.full(len(ne), -10.0)])
    zeros = np.zeros_like(pos)
    return ref.observe(t, pos, zeros, zeros, obstacles, radii, leader, [0, 1, 2], True)


def test_counts_each_separation_violation_once(mission):
    ref = Referee(mission, min_separation_m=2.0)
    far = np.array([[0.0, 0.0], [0.0, 10.0], [0.0, 20.0]])
    close = np.array([[0.0, 0.0], [0.0, 1.0], [0.0, 20.0]])
    for t, ne in enumerate([far, close, close, far, close]):
        observe(ref, float(t), ne)
    assert ref.separation_violations == 2
    assert ref.min_separation_seen_m == pytest.approx(1.0)


def test_counts_obstacle_violations_against_its_surface(mission):
    ref = Referee(mission, min_separation_m=2.0)
    ne = np.array([[0.0, 0.0], [0.0, 10.0], [0.0, 20.0]])
    radius = np.array([3.0])
    # Surface clearances 12.5, 2.5 and 1.5 m: only the third drone is too close.
    near, far = np.array([[0.0, 15.5]]), np.array([[0.0, 60.0]])
    for obstacle in (near, near, far, near):
        observe(ref, 0.0, ne, obstacle, radius)
    assert ref.obstacle_violations == 2, "each onset counts once"
    assert ref.min_obstacle_clearance_m == pytest.approx(1.5)
    assert ref.collisions == 2 and ref.separation_violations == 0


def test_leader_changes_and_completion(mission):
    ref = Referee(mission, min_separation_m=2.0)
    goal_slots = mission.tshape(mission.route.goal_ne_m).slots_ne_m()
    observe(ref, 0.0, goal_slots + 30.0, leader=1)
    observe(ref, 1.0, goal_slots + 10.0, leader=2)
    assert ref.completed_s is None
    d = observe(ref, 2.0, goal_slots + np.array([0.5, -0.5]), leader=2)
    assert ref.completed_s == 2.0
    assert ref.leader_changes == 1
    assert d == pytest.approx(0.0, abs=1e-9)
    assert ref.path_length_m == pytest.approx(np.full(3, np.hypot(20, 20) + np.hypot(9.5, 10.5)))


def test_times_each_obstacles_first_breach(mission):
    ref = Referee(mission, min_separation_m=2.0)
    ne = np.array([[0.0, 0.0], [0.0, 10.0], [0.0, 20.0]])
    radii = np.array([1.0, 1.0])
    far = np.array([[50.0, 0.0], [50.0, 20.0]])
    second_near = np.array([[50.0, 0.0], [0.0, 22.0]])  # 1 m from the third drone's surface
    both_near = np.array([[0.0, 2.0], [0.0, 22.0]])
    for t, obstacles in enumerate([far, second_near, far, both_near, both_near]):
        observe(ref, float(t), ne, obstacles, radii)
    assert ref.first_violation_by_obstacle_s == [3.0, 1.0]
    assert ref.first_obstacle_violation_s == 1.0
