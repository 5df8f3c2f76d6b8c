"""Optimal slot assignment (λ = 0), the apex-first rule, re-centring, C-CAPT."""

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flightsw.core.assignment import (
    active_slots_fr_m,
    assign_slots,
    assignment_cost_m2,
    ccapt_condition_holds,
    ccapt_separation_m,
    leader_after_assignment,
    recentred_slots_fr_m,
    squared_distances_m2,
    synchronized_min_distance_m,
)
from flightsw.core.formation import v2_slots_fr_m, v_slots_fr_m
from flightsw.core.metrics import d_rms_m
from flightsw.core.tshape import TShape


def brute_force(positions, slots, subset):
    """Every injective drone -> slot map allowed by the rule; returns (best cost, its
    assignment, gap to the second best)."""
    cost = squared_distances_m2(positions, slots)
    n, m = cost.shape
    pool = range(n) if subset == "front" else range(m)
    perms = np.array(
        [p for p in itertools.permutations(pool, n) if n == 0 or 0 in p], dtype=int
    ).reshape(-1, n)
    totals = cost[np.arange(n), perms].sum(axis=1)
    order = np.argsort(totals, kind="stable")
    gap = totals[order[1]] - totals[order[0]] if len(order) > 1 else math.inf
    return float(totals[order[0]]), perms[order[0]], float(gap)


@settings(max_examples=150)
@given(
    n=st.integers(1, 7),
    extra=st.integers(0, 2),
    seed=st.integers(0, 2**32 - 1),
    subset=st.sampled_from(["front", "best"]),
)
def test_assignment_equals_brute_force(n, extra, seed, subset):
    m = min(n + extra, 8)
    rng = np.random.default_rng(seed)
    slots = rng.uniform(-10.0, 10.0, (m, 2))
    positions = rng.uniform(-10.0, 10.0, (n, 2))
    slot_of, cost = assign_slots(positions, slots, subset)
    best, best_slots, gap = brute_force(positions, slots, subset)
    assert cost == pytest.approx(best, rel=1e-9, abs=1e-9)
    assert cost == pytest.approx(assignment_cost_m2(positions, slots, slot_of), rel=1e-12)
    assert len(set(slot_of.tolist())) == n
    assert 0 in slot_of  # the apex is always filled
    if gap > 1e-6:
        assert slot_of.tolist() == best_slots.tolist()


def test_best_rule_fills_the_apex_even_when_nobody_is_near_it():
    slots = np.array([[100.0, 0.0], [0.0, 0.0], [0.0, 5.0], [0.0, -5.0]])
    positions = np.array([[0.0, 0.1], [0.0, 5.1]])
    slot_of, _ = assign_slots(positions, slots, "best")
    assert 0 in slot_of
    # Unconstrained, both drones would stay on slots 1 and 2.
    assert sorted(slot_of.tolist()) in ([0, 1], [0, 2])


def test_front_rule_uses_the_first_n_slots():
    slots = v_slots_fr_m(5, 5.0)
    positions = slots[[4, 3, 2, 1]] + 0.1  # drone on the apex lost; the rest as they were
    slot_of, _ = assign_slots(positions, slots, "front")
    assert sorted(slot_of.tolist()) == [0, 1, 2, 3]


def test_best_rule_breaks_exact_ties_towards_lower_slots():
    slots = np.array([[0.0, 0.0], [0.0, 5.0], [0.0, -5.0]])
    positions = np.array([[0.0, 0.0], [5.0, 0.0]])  # equidistant from slots 1 and 2
    slot_of, _ = assign_slots(positions, slots, "best")
    assert slot_of.tolist() == [0, 1]


def test_more_drones_than_slots_is_an_error():
    with pytest.raises(ValueError):
        assign_slots(np.zeros((3, 2)), np.zeros((2, 2)))


def test_no_drones():
    slot_of, cost = assign_slots(np.zeros((0, 2)), np.zeros((3, 2)))
    assert slot_of.shape == (0,) and cost == 0.0
    assert leader_after_assignment(slot_of) is None


def test_lost_drone_leaves_the_apex_filled_and_the_model_recentred():
    model = v_slots_fr_m(8, 5.0)
    model = model - model.mean(axis=0)
    alive = [1, 2, 3, 4, 5, 6, 7]  # the leader (on the apex) is lost
    reduced = active_slots_fr_m(model, len(alive))
    assert reduced.shape == (7, 2)
    assert np.allclose(reduced.mean(axis=0), 0.0)
    assert np.allclose(reduced - reduced[0], model[:7] - model[0])  # same shape, the front
    shape = TShape(reduced, np.array([50.0, 20.0]), 0.3)
    slots_ne = shape.slots_ne_m()
    assert np.allclose(slots_ne.mean(axis=0), [50.0, 20.0])  # desired centroid kept
    before = TShape(model, np.array([50.0, 20.0]), 0.3).slots_ne_m()
    slot_of, _ = assign_slots(before[alive], slots_ne)
    assert leader_after_assignment(slot_of) is not None
    assert 0 in slot_of


def test_recentred_slots_for_the_best_rule():
    slots = np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 4.0], [9.0, 9.0]])
    out = recentred_slots_fr_m(slots, np.array([0, 1, 2]))
    assert np.allclose(out[[0, 1, 2]].mean(axis=0), 0.0)
    assert np.allclose(out - out[0], slots - slots[0])


@given(seed=st.integers(0, 2**32 - 1), heading=st.floats(-math.pi, math.pi))
def test_d_rms_is_zero_when_drones_sit_on_their_assigned_slots(seed, heading):
    rng = np.random.default_rng(seed)
    model = v2_slots_fr_m(8, 5.0)
    model = model - model.mean(axis=0)
    slots_ne = TShape(model, rng.uniform(-100, 100, 2), heading).slots_ne_m()
    positions = slots_ne[rng.permutation(8)]
    slot_of, cost = assign_slots(positions, slots_ne)
    assert cost == pytest.approx(0.0, abs=1e-9)
    assert np.allclose(positions, slots_ne[slot_of])
    assert d_rms_m(positions, model[slot_of]) == pytest.approx(0.0, abs=1e-9)


def test_d_rms_of_a_registration_hand_computed():
    # The 3-drone case of test_metrics: model d_c = 3, sqrt(11.25), sqrt(11.25); drones at
    # (0, 4), (3, 2), (0, 0) (centroid (1, 2): d = sqrt(5), 2, sqrt(5)) registered onto the
    # model slots (3, 0), (-1.5, 3), (-1.5, -3) as they are placed (identity placement).
    model = np.array([[3.0, 0.0], [-1.5, 3.0], [-1.5, -3.0]])
    scene = np.array([[0.0, 4.0], [3.0, 2.0], [0.0, 0.0]])
    slot_of, cost = assign_slots(scene, model)
    # Hand: (0,4)->(-1.5,3): 3.25; (3,2)->(3,0): 4; (0,0)->(-1.5,-3): 11.25. Total 18.5, the
    # least of the six permutations.
    assert slot_of.tolist() == [1, 0, 2]
    assert cost == pytest.approx(18.5)
    d_c = np.array([math.sqrt(11.25), 3.0, math.sqrt(11.25)])
    d = np.array([math.sqrt(5.0), 2.0, math.sqrt(5.0)])
    assert d_rms_m(scene, model[slot_of]) == pytest.approx(math.sqrt(((d_c - d) ** 2).sum()))


# --- C-CAPT ---------------------------------------------------------------------------------


def spaced_points(rng, count, min_sep, box):
    """Rejection sampling: ``count`` points in a square of side ``box``, pairwise farther
    than ``min_sep``."""
    pts = []
    while len(pts) < count:
        p = rng.uniform(-box / 2, box / 2, 2)
        if all(np.hypot(*(p - q)) > min_sep for q in pts):
            pts.append(p)
    return np.array(pts)


@settings(max_examples=200)
@given(
    n=st.integers(2, 12),
    extra=st.integers(0, 3),
    seed=st.integers(0, 2**32 - 1),
    radius=st.floats(0.2, 1.0),
    subset=st.sampled_from(["front", "best"]),
    box_factor=st.floats(1.0, 3.0),
)
def test_ccapt_optimal_straight_lines_keep_two_radii(n, extra, seed, radius, subset, box_factor):
    rng = np.random.default_rng(seed)
    delta = ccapt_separation_m(radius) * 1.0001
    box = delta * math.sqrt(n + extra) * box_factor * 1.5
    starts = spaced_points(rng, n, delta, box)
    goals = spaced_points(rng, n + extra, delta, box) + rng.uniform(-box, box, 2)
    assert ccapt_condition_holds(starts, goals, radius)
    slot_of, _ = assign_slots(starts, goals, subset)
    d_min = synchronized_min_distance_m(starts, goals[slot_of])
    assert d_min >= 2.0 * radius
    # The proof's bound: min over time >= min(start, goal spacing) / sqrt(2).
    assert d_min >= delta / 1.0001 / math.sqrt(2.0) - 1e-9


def test_ccapt_condition_detects_close_pairs():
    r = 0.5
    ok = np.array([[0.0, 0.0], [1.5, 0.0]])  # 1.5 > 2*sqrt(2)*0.5 = 1.414
    bad = np.array([[0.0, 0.0], [1.4, 0.0]])
    assert ccapt_condition_holds(ok, ok + 10.0, r)
    assert not ccapt_condition_holds(bad, ok, r)
    assert not ccapt_condition_holds(ok, bad, r)


def test_a_non_optimal_assignment_can_collide():
    # Two drones swapping places head-on meet in the middle; the optimal one does not swap.
    starts = np.array([[0.0, 0.0], [10.0, 0.0]])
    goals = np.array([[0.0, 0.0], [10.0, 0.0]])
    assert synchronized_min_distance_m(starts, goals[[1, 0]]) == pytest.approx(0.0)
    slot_of, _ = assign_slots(starts, goals)
    assert synchronized_min_distance_m(starts, goals[slot_of]) == pytest.approx(10.0)


@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 6))
def test_synchronized_min_distance_matches_dense_sampling(seed, n):
    rng = np.random.default_rng(seed)
    s = rng.uniform(-10, 10, (n, 2))
    e = rng.uniform(-10, 10, (n, 2))
    beta = np.linspace(0.0, 1.0, 2001)[:, None, None]
    traj = (1 - beta) * s[None] + beta * e[None]  # (T, n, 2)
    i, j = np.triu_indices(n, 1)
    sampled = np.linalg.norm(traj[:, i] - traj[:, j], axis=2).min()
    exact = synchronized_min_distance_m(s, e)
    assert exact <= sampled + 1e-12
    assert exact == pytest.approx(sampled, abs=0.05)


@pytest.mark.parametrize("m", [7, 8])
@pytest.mark.parametrize("subset", ["front", "best"])
@pytest.mark.parametrize("seed", range(3))
def test_assignment_equals_brute_force_for_seven_drones(m, subset, seed):
    rng = np.random.default_rng(seed)
    slots = v2_slots_fr_m(m, 5.0) + rng.normal(0.0, 0.5, (m, 2))
    positions = rng.uniform(-12.0, 6.0, (7, 2))
    slot_of, cost = assign_slots(positions, slots, subset)
    best, best_slots, gap = brute_force(positions, slots, subset)
    assert cost == pytest.approx(best, rel=1e-9)
    if gap > 1e-6:
        assert slot_of.tolist() == best_slots.tolist()
