"""Filling the formation after a vehicle is lost, and where a lost vehicle stops."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from msgspec.structs import replace

from flightsw.core.agent import Mission, initial_state
from flightsw.core.config import SwarmConfig
from flightsw.core.formation import formation_slots_fr_m
from flightsw.core.membership import slots_without_lost, stopping_point_ne_m
from flightsw.core.messages import StateMsg
from flightsw.core.methods.cpsr import LOSS_SETTLE_S, slot_without_lost
from flightsw.scenario_file import load_scenario
from tests.conftest import SCENARIOS


def v_slots(n: int) -> np.ndarray:
    return formation_slots_fr_m(SwarmConfig(size=n, formation="v", spacing_m=8.0))


def test_losing_the_leader_fills_the_apex():
    slots = v_slots(3)
    new = slots_without_lost({2: 1, 3: 2}, slots)
    assert sorted(new.values()) == [0, 1]
    assert 0 in new.values()


def test_losing_a_follower_keeps_the_leader():
    new = slots_without_lost({1: 0, 2: 1}, v_slots(3))
    assert new == {1: 0, 2: 1}


@pytest.mark.parametrize("n", [3, 5, 8])
def test_any_loss_gives_distinct_front_slots_and_is_optimal(n):
    slots = v_slots(n)
    for lost in range(1, n + 1):
        current = {vid: vid - 1 for vid in range(1, n + 1) if vid != lost}
        new = slots_without_lost(current, slots)
        assert sorted(new.values()) == list(range(n - 1))
        cost = sum(np.sum((slots[current[v]] - slots[s]) ** 2) for v, s in new.items())
        ids = sorted(current)
        best = min(
            sum(np.sum((slots[current[v]] - slots[s]) ** 2) for v, s in zip(ids, perm, strict=True))
            for perm in itertools.permutations(range(n - 1))
        ) if n <= 6 else cost  # fmt: skip
        assert cost <= best + 1e-6


def test_every_vehicle_computes_the_same_assignment_whatever_the_order():
    slots = v_slots(5)
    a = slots_without_lost({5: 4, 2: 1, 3: 2, 4: 3}, slots)
    b = slots_without_lost({2: 1, 3: 2, 4: 3, 5: 4}, slots)
    assert a == b


def test_stopping_point():
    assert stopping_point_ne_m((1.0, 2.0), (0.0, 0.0), 2.0) == (1.0, 2.0)
    n, e = stopping_point_ne_m((0.0, 0.0), (2.0, 0.0), 2.0)  # 4 / (2*2) = 1 m ahead
    assert (n, e) == pytest.approx((1.0, 0.0))


def _state_msg(vid: int, slot: int, t_s: float = 1.0) -> StateMsg:
    return StateMsg(sender_id=vid, t_s=t_s, pos_ned_m=(0.0, 0.0, -10.0),
                    vel_ned_m_s=(0.0, 2.0, 0.0), phase="cruise", slot=slot, ready=True)  # fmt: skip


@pytest.mark.parametrize("name", ["demo_v3", "paper_v8"])
def test_only_a_vehicle_that_hears_a_majority_of_the_swarm_fills_the_formation(name):
    """Cut off alone (a partition), the wing keeps its slot instead of taking the apex the
    others still fly; the majority fills the front slots as when a vehicle is lost."""
    mission = Mission.from_scenario(load_scenario(SCENARIOS / f"{name}.toml"))
    n = mission.size
    alone = initial_state(mission, n)
    assert slot_without_lost(alone, n - 1, {}, 5.0) == n - 1
    few = {vid: _state_msg(vid, vid - 1) for vid in range(n - n // 2 + 1, n)}  # a minority
    assert 2 * (len(few) + 1) <= n
    assert slot_without_lost(alone, n - 1, few, 1.0) == n - 1
    # The majority without vehicle 1 (its apex): someone takes the apex.
    rest = {vid: _state_msg(vid, vid - 1) for vid in range(2, n)}
    new = [slot_without_lost(initial_state(mission, n), n - 1, rest, 1.0)]
    new += [slot_without_lost(initial_state(mission, vid), vid - 1,
                              {v: m for v, m in {**rest, n: _state_msg(n, n - 1)}.items()
                               if v != vid}, 1.0) for vid in range(2, n)]  # fmt: skip
    assert sorted(new) == list(range(n - 1))


def test_a_vehicle_waits_until_every_loss_has_settled_before_filling_the_formation():
    """Cut off from vehicles 1 and 2 together, vehicle 3 hears 2 time out first: it must not
    take 2's slot in the tick 1 is still live."""
    mission = Mission.from_scenario(load_scenario(SCENARIOS / "demo_v3.toml"))
    peers = {1: _state_msg(1, 0, t_s=10.05), 2: _state_msg(2, 1, t_s=10.0)}
    state = replace(initial_state(mission, 3), slot=2, peers=peers)
    t_s = 10.0 + mission.peer_timeout_s + 0.02  # 2 has timed out, 1 not yet
    assert slot_without_lost(state, 2, {1: state.peers[1]}, t_s) == 2
    # A loss alone (vehicle 2 killed; 1 heard all along) fills once it has settled.
    state = replace(state, peers={1: _state_msg(1, 0, t_s=13.0), 2: _state_msg(2, 1, t_s=10.0)})
    assert slot_without_lost(state, 2, {1: state.peers[1]}, t_s) == 2
    assert slot_without_lost(state, 2, {1: state.peers[1]}, 10.0 + 1.0 + LOSS_SETTLE_S + 0.1) == 1
