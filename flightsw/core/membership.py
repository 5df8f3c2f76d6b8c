"""Who is still in the swarm, and which slots the remaining vehicles take.

A vehicle whose agent falls silent (killed, crashed, out of range) is left out of the swarm's
decisions after the peer timeout; its autopilot's offboard-loss failsafe makes it hold where
it is. The others then

- fill the formation without it: the live vehicles take the first slots (the apex first), each
  moving as little as possible in the model; every vehicle computes this from the same
  numbers (the slots the live vehicles announce in their states), so all reach the same
  assignment without another message;
- keep clear of it: its last known position, carried on by the distance it needs to stop,
  stays a hazard for the safety filter.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from flightsw.core.assignment import assign_cost_matrix, squared_distances_m2


def slots_without_lost(
    slot_by_vehicle: Mapping[int, int], slots_fr_m: np.ndarray
) -> dict[int, int]:
    """New slot of every live vehicle ``{vehicle id: slot}`` given their current slots.

    The live vehicles take slots ``0 .. n-1`` (the apex first); the assignment minimises the
    summed squared distance in the model between each vehicle's current slot and its new one
    (ties: lower vehicle id first). A vehicle already in ``0 .. n-1`` keeps its slot when no
    one else needs it."""
    ids = sorted(slot_by_vehicle)
    n = len(ids)
    if n == 0:
        return {}
    model = np.asarray(slots_fr_m, dtype=float)
    current = model[[min(slot_by_vehicle[i], len(model) - 1) for i in ids]]
    cost = squared_distances_m2(current, model[:n])
    # A tiny preference for keeping one's own slot and for lower ids makes the optimum unique.
    for row, vid in enumerate(ids):
        own = slot_by_vehicle[vid]
        if own < n:
            cost[row, own] -= 1e-6
        cost[row] += 1e-9 * row
    slot_of = assign_cost_matrix(cost)
    return {vid: int(slot_of[row]) for row, vid in enumerate(ids)}


def stopping_point_ne_m(
    pos_ne_m: tuple[float, float], vel_ne_m_s: tuple[float, float], max_accel_m_s2: float
) -> tuple[float, float]:
    """Where a vehicle moving at ``vel_ne_m_s`` comes to rest braking at ``max_accel_m_s2``."""
    speed = math.hypot(*vel_ne_m_s)
    if speed == 0.0:
        return pos_ne_m
    reach = speed / (2.0 * max_accel_m_s2)  # v²/2a along the unit vector v/|v|
    return (pos_ne_m[0] + vel_ne_m_s[0] * reach, pos_ne_m[1] + vel_ne_m_s[1] * reach)
