"""Re-formation registration (paper §2.3): who takes which slot, and who leads.

The pieces live in :mod:`flightsw.core.assignment` (λ = 0: optimal assignment, the
apex-first rule for lost drones, C-CAPT) and :mod:`flightsw.core.tps` (λ > 0: TPS-RPM with
deterministic annealing); this module re-exports them and adds the hysteresis that keeps
slots and leadership from flapping when the drones' positions are noisy.

Pipeline for one tick, all in the swarm frame (north, east, metres)::

    model_fr = active_slots_fr_m(formation_fr, n_alive)          # re-centred model
    slots_ne = TShape(model_fr, desired_centroid_ne, heading).slots_ne_m()
    state, changed = reassign(state, positions_ne, slots_ne, t_s, params)
    leader = state.leader

``positions_ne`` rows and ``state.slot_of_drone`` rows are the same drones: when a drone is
lost, delete its row from both; the held assignment then no longer fills the apex (or uses
a slot past the front ``n``) and is replaced at once, whatever the dwell time.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np

from flightsw.core.assignment import (
    APEX_SLOT,
    SubsetRule,
    active_slots_fr_m,
    assign_cost_matrix,
    assign_slots,
    assignment_cost_m2,
    ccapt_condition_holds,
    ccapt_separation_m,
    leader_after_assignment,
    recentred_slots_fr_m,
    squared_distances_m2,
    synchronized_min_distance_m,
)
from flightsw.core.tps import RegistrationResult, TpsRpmParams, TpsWarp, tps_rpm

__all__ = [
    "APEX_SLOT",
    "Assignment",
    "ReassignParams",
    "RegistrationResult",
    "SubsetRule",
    "TpsRpmParams",
    "TpsWarp",
    "active_slots_fr_m",
    "assign_cost_matrix",
    "assign_slots",
    "assignment_cost_m2",
    "assignment_is_valid",
    "ccapt_condition_holds",
    "ccapt_separation_m",
    "leader_after_assignment",
    "reassign",
    "recentred_slots_fr_m",
    "squared_distances_m2",
    "synchronized_min_distance_m",
    "tps_rpm",
]


@dataclass(frozen=True)
class ReassignParams:
    """Hysteresis. A new assignment (the *challenger*) replaces the held one only if

    - it lowers the motion cost ``Σ_i ‖x_i − v_π(i)‖²`` by more than ``relative_margin`` of
      the held cost *and* by more than ``absolute_margin_m2_per_drone`` per drone,
    - it has done so on every call for ``confirm_s`` (the same challenger throughout: a
      one-tick excursion of noise does not count), and
    - the held one has been kept ``min_dwell_s``.

    Defaults: 10 %, 1 m² per drone (a drone 1 m off its slot is noise, not a reason to
    reshuffle), 0.5 s, 2 s."""

    relative_margin: float = 0.10
    absolute_margin_m2_per_drone: float = 1.0
    confirm_s: float = 0.5
    min_dwell_s: float = 2.0
    subset: SubsetRule = "front"


@dataclass(frozen=True)
class Assignment:
    """A held assignment: ``slot_of_drone`` ``(n,)``, the time it was adopted, and the
    challenger that currently beats it (``(n,)`` or ``None``) with the time it started to."""

    slot_of_drone: np.ndarray
    adopted_s: float
    challenger: np.ndarray | None = None
    challenger_since_s: float = math.nan

    @cached_property
    def leader(self) -> int | None:
        """The drone on the apex slot (asked every tick: found once)."""
        return leader_after_assignment(self.slot_of_drone)


def assignment_is_valid(
    slot_of_drone: np.ndarray, n: int, m: int, subset: SubsetRule = "front"
) -> bool:
    """One distinct slot in ``range(m)`` per drone (``range(n)`` for ``"front"``), apex
    filled when ``n >= 1``."""
    s = np.asarray(slot_of_drone)
    limit = n if subset == "front" else m
    if s.shape != (n,) or len(np.unique(s)) != n:
        return False
    if n and (s.min() < 0 or s.max() >= limit):
        return False
    return n == 0 or bool(np.any(s == APEX_SLOT))


def reassign(
    prev: Assignment | None,
    positions_ne_m: np.ndarray,
    slots_ne_m: np.ndarray,
    t_s: float,
    params: ReassignParams | None = None,
    candidate: np.ndarray | None = None,
    cost_m2: Callable[[np.ndarray], float] | None = None,
) -> tuple[Assignment, bool]:
    """The assignment to hold at ``t_s`` and whether it changed.

    ``positions_ne_m`` ``(n, 2)``, ``slots_ne_m`` ``(m, 2)`` (the TShape's slots, swarm
    frame). ``candidate`` ``(n,)`` is a proposed assignment (e.g. from :func:`tps_rpm`);
    by default the optimal one of :func:`assign_slots`. An invalid or missing ``prev`` is
    replaced by the candidate at once; otherwise the rules of :class:`ReassignParams`, the
    two compared by ``cost_m2(slot_of_drone)`` (by default ``Σ_i ‖x_i − v_π(i)‖²``).
    Pure: the caller keeps the returned state (it also carries the challenger, so keep it
    even when ``changed`` is False).
    """
    params = params if params is not None else ReassignParams()
    pos = np.asarray(positions_ne_m, dtype=float)
    slots = np.asarray(slots_ne_m, dtype=float)
    n, m = len(pos), len(slots)
    if candidate is None:
        new, new_cost = assign_slots(pos, slots, params.subset)
    else:
        new = np.asarray(candidate, dtype=int)
        new_cost = assignment_cost_m2(pos, slots, new)
    if cost_m2 is None:

        def cost_m2(slot_of_drone: np.ndarray) -> float:
            return assignment_cost_m2(pos, slots, slot_of_drone)

    else:
        new_cost = cost_m2(new)
    if prev is None or not assignment_is_valid(prev.slot_of_drone, n, m, params.subset):
        return Assignment(slot_of_drone=new, adopted_s=t_s), True
    if np.array_equal(new, prev.slot_of_drone):
        return _without_challenger(prev), False
    held_cost = cost_m2(prev.slot_of_drone)
    gain = held_cost - new_cost
    beats = gain > params.relative_margin * held_cost and gain > (
        params.absolute_margin_m2_per_drone * n
    )
    if not beats:
        return _without_challenger(prev), False
    same = prev.challenger is not None and np.array_equal(prev.challenger, new)
    since = prev.challenger_since_s if same else t_s
    if t_s - since >= params.confirm_s and t_s - prev.adopted_s >= params.min_dwell_s:
        return Assignment(slot_of_drone=new, adopted_s=t_s), True
    if same:
        return prev, False
    return replace(prev, challenger=new, challenger_since_s=t_s), False


def _without_challenger(state: Assignment) -> Assignment:
    if state.challenger is None:
        return state
    return replace(state, challenger=None, challenger_since_s=math.nan)
