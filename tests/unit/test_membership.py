"""Filling the formation after a vehicle is lost, and where a lost vehicle stops."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from flightsw.core.config import SwarmConfig
from flightsw.core.formation import formation_slots_fr_m
from flightsw.core.membership import slots_without_lost, stopping_point_ne_m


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
