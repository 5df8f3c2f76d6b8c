"""Reassignment with hysteresis: leadership moves when it should, and only then."""

import numpy as np
import pytest

from flightsw.core.assignment import active_slots_fr_m, assign_slots
from flightsw.core.formation import v2_slots_fr_m, v_slots_fr_m
from flightsw.core.registration import (
    Assignment,
    ReassignParams,
    assignment_is_valid,
    reassign,
    tps_rpm,
)
from flightsw.core.tshape import TShape

PAPER_V3 = v_slots_fr_m(3, 8.0) - v_slots_fr_m(3, 8.0).mean(axis=0)  # paper_v3.toml


def slots_at(model_fr, centroid_ne, heading=0.0):
    return TShape(model_fr, np.asarray(centroid_ne, float), heading).slots_ne_m()


def test_first_call_adopts_the_optimal_assignment():
    slots = slots_at(PAPER_V3, [0.0, 0.0])
    state, changed = reassign(None, slots[[1, 0, 2]], slots, 0.0)
    assert changed
    assert state.slot_of_drone.tolist() == [1, 0, 2]
    assert state.leader == 1
    assert state.adopted_s == 0.0


@pytest.mark.parametrize("model", [PAPER_V3, v2_slots_fr_m(8, 5.0)])
def test_noise_around_a_stable_configuration_never_flips(model):
    # Drones hold fixed offsets of up to 1.5 m from their slots (a formation still settling)
    # and the positions carry 0.3 m of noise per tick; 60 s at 10 Hz, the formation moving.
    model = model - model.mean(axis=0)
    n = len(model)
    rng = np.random.default_rng(42)
    offsets = rng.uniform(-1.5, 1.5, (n, 2)) / np.sqrt(2.0)
    state = Assignment(slot_of_drone=np.arange(n), adopted_s=-10.0)
    for tick in range(600):
        t = tick * 0.1
        slots = slots_at(model, [2.0 * t, 0.5 * t], 0.2)
        positions = slots + offsets + rng.normal(0.0, 0.3, (n, 2))
        state, changed = reassign(state, positions, slots, t)
        assert not changed, f"flipped at t = {t:.1f} s"
    assert state.leader == 0


def test_near_tie_flaps_without_hysteresis_but_not_with_it():
    # Two drones midway between the two wing slots (an exact tie): the optimum flips with
    # almost every draw of 0.3 m noise; the held assignment never does (a challenger must
    # keep beating it by the margins for confirm_s = 0.5 s, here 6 ticks in a row).
    slots = slots_at(PAPER_V3, [0.0, 0.0])
    mid = slots[1:].mean(axis=0)
    dx = np.array([1.0, 0.0])
    base = np.array([slots[0], mid + dx, mid - dx])
    rng = np.random.default_rng(0)
    state = None
    raw_flips = changes = 0
    last_raw = None
    for tick in range(600):
        t = tick * 0.1
        positions = base + rng.normal(0.0, 0.3, base.shape)
        raw, _ = assign_slots(positions, slots)
        raw_flips += last_raw is not None and raw.tolist() != last_raw
        last_raw = raw.tolist()
        state, changed = reassign(state, positions, slots, t)
        changes += changed and tick > 0
    assert raw_flips > 100
    assert changes == 0


def test_paper_case_uav2_takes_the_apex():
    # Paper §2.3/§3: UAV1 (apex) slowed down and swerved right to avoid the obstacle, UAV2
    # (right wing) kept going and is now ahead; UAV3 is near its slot. The desired centroid
    # keeps advancing; UAV2 becomes the leader and UAV1 takes UAV2's old slot.
    heading = np.pi / 2  # flying east
    state = Assignment(slot_of_drone=np.array([0, 1, 2]), adopted_s=0.0)
    slots = slots_at(PAPER_V3, [0.0, 100.0], heading)
    positions = np.array(
        [
            slots[1] + [1.0, -2.0],  # UAV1: fell behind and to the right
            slots[0] + [0.5, -1.0],  # UAV2: near the apex
            slots[2] + [0.0, -1.0],  # UAV3: a little behind its own slot
        ]
    )
    for t in (10.0, 10.1, 10.2, 10.3, 10.4):  # the challenger must persist for 0.5 s
        state, changed = reassign(state, positions, slots, t)
        assert not changed and state.leader == 0
        assert state.challenger.tolist() == [1, 0, 2]
        assert state.challenger_since_s == 10.0
    new, changed = reassign(state, positions, slots, 10.5)
    assert changed
    assert new.slot_of_drone.tolist() == [1, 0, 2]
    assert new.leader == 1
    assert new.adopted_s == 10.5
    assert new.challenger is None
    # TPS-RPM (λ > 0) proposes the same.
    assert tps_rpm(positions, slots).slot_of_drone.tolist() == [1, 0, 2]


def test_a_better_assignment_waits_for_the_dwell_time():
    slots = slots_at(PAPER_V3, [0.0, 0.0])
    swapped = slots[[1, 0, 2]]
    params = ReassignParams(min_dwell_s=2.0, confirm_s=0.0)
    state = Assignment(slot_of_drone=np.array([0, 1, 2]), adopted_s=5.0)
    held, changed = reassign(state, swapped, slots, 6.0, params)
    assert not changed and held.slot_of_drone.tolist() == [0, 1, 2]
    new, changed = reassign(held, swapped, slots, 7.0, params)
    assert changed and new.slot_of_drone.tolist() == [1, 0, 2]


def test_margins_relative_and_absolute():
    slots = np.array([[0.0, 0.0], [0.0, 10.0]])
    params = ReassignParams(confirm_s=0.0)
    state = Assignment(slot_of_drone=np.array([0, 1]), adopted_s=0.0)
    # Held cost 2*(5.5^2) = 60.5 vs swapped 2*(4.5^2) = 40.5: gain 20 > 10 % and > 2 m^2.
    pos = np.array([[0.0, 5.5], [0.0, 4.5]])
    assert reassign(state, pos, slots, 10.0, params)[1]
    # Gain 2*(5.05^2 - 4.95^2) = 2.0 m^2: not above 10 % of the held 51 m^2.
    pos = np.array([[0.0, 5.05], [0.0, 4.95]])
    assert not reassign(state, pos, slots, 10.0, params)[1]
    # Small cost and a big relative gain, but under the absolute margin (1 m^2 per drone).
    tight = np.array([[0.0, 0.2], [0.0, 0.1]])
    slots2 = np.array([[0.0, 0.0], [0.0, 0.3]])
    st2 = Assignment(slot_of_drone=np.array([0, 1]), adopted_s=0.0)
    # held: 0.04 + 0.04 = 0.08; swapped: 0.01 + 0.01 = 0.02 -> gain 0.06 (75 %) < 2 m^2
    assert not reassign(st2, tight, slots2, 10.0, params)[1]
    assert assign_slots(tight, slots2)[0].tolist() == [1, 0]


def test_lost_leader_is_replaced_at_once():
    model = v2_slots_fr_m(8, 5.0)
    model = model - model.mean(axis=0)
    slots8 = slots_at(model, [0.0, 0.0])
    state = Assignment(slot_of_drone=np.arange(8), adopted_s=100.0)
    # Drone 0 (the leader) is lost: drop its row; the rest hold slots 1..7.
    held = Assignment(slot_of_drone=state.slot_of_drone[1:], adopted_s=state.adopted_s)
    slots7 = slots_at(active_slots_fr_m(model, 7), [0.0, 0.0])
    assert not assignment_is_valid(held.slot_of_drone, 7, 7)
    new, changed = reassign(held, slots8[1:], slots7, 100.5)  # inside the dwell time
    assert changed
    assert new.leader is not None
    assert sorted(new.slot_of_drone.tolist()) == list(range(7))


def test_candidate_from_tps_rpm_is_held_to_the_same_rules():
    slots = slots_at(PAPER_V3, [0.0, 0.0])
    state = Assignment(slot_of_drone=np.array([0, 1, 2]), adopted_s=0.0)
    positions = slots + 0.2
    cand = tps_rpm(positions, slots).slot_of_drone
    held, changed = reassign(state, positions, slots, 10.0, candidate=cand)
    assert not changed and held is state
    # A worse candidate does not replace the held assignment.
    worse = np.array([1, 0, 2])
    held, changed = reassign(state, positions, slots, 10.0, candidate=worse)
    assert not changed


def test_assignment_validity():
    assert assignment_is_valid(np.array([2, 0, 1]), 3, 3)
    assert not assignment_is_valid(np.array([2, 2, 1]), 3, 3)  # duplicate
    assert not assignment_is_valid(np.array([3, 1, 2]), 3, 4)  # apex empty, past the front
    assert assignment_is_valid(np.array([3, 0, 2]), 3, 4, "best")
    assert not assignment_is_valid(np.array([0, 1]), 3, 3)  # wrong length


def test_a_challenger_that_does_not_persist_is_forgotten():
    slots = slots_at(PAPER_V3, [0.0, 0.0])
    state = Assignment(slot_of_drone=np.array([0, 1, 2]), adopted_s=0.0)
    swapped = slots[[1, 0, 2]]
    state, changed = reassign(state, swapped, slots, 10.0)
    assert not changed and state.challenger is not None
    state, changed = reassign(state, slots, slots, 10.2)  # back on the held slots
    assert not changed and state.challenger is None
    state, changed = reassign(state, swapped, slots, 10.4)
    assert not changed and state.challenger_since_s == 10.4  # the clock restarts
    state, changed = reassign(state, swapped, slots, 10.9)
    assert changed and state.leader == 1
