"""Optimal assignment of identical drones to formation slots (the paper's λ = 0 registration).

With λ = 0 the paper's E_TPS reduces to ``Σ_i ‖x_i − v_π(i)‖²``: the drones (the *scene*,
``positions_ne_m`` ``(n, 2)``) are mapped onto the model slots (``slots_ne_m`` ``(m, 2)``,
both in the swarm frame, north, east, metres) by the assignment π that minimises the sum of
squared distances, solved exactly with :func:`scipy.optimize.linear_sum_assignment`.

Fewer drones than slots (``n < m``: a drone was lost, or the model has spare slots). Slots
are ordered by priority: slot 0 is the apex (the leader's slot), then front to back. Two
rules, both of which always fill the apex when ``n >= 1``:

``"front"`` (default)
    The drones occupy the first ``n`` slots, the front of the formation; the highest-index
    slots are the ones left empty. The assignment onto those ``n`` slots is optimal. This
    keeps the formation's shape (a V of 8 minus one is a V of 7) and a fixed model, so
    d_rms and hysteresis compare like with like. Re-centre the model with
    :func:`active_slots_fr_m` *before* placing it (the desired centroid stays the reference).
``"best"``
    Any ``n`` slots that include slot 0, chosen with the assignment to minimise the cost (a
    constrained assignment: slot 0 gets a bias larger than any cost difference, so every
    optimum uses it). Exact ties are broken towards lower slot indices (a perturbation of
    ``1e-12`` of the cost scale per index). Less motion, but the shape may have holes; the
    caller re-centres on the slots in use with :func:`recentred_slots_fr_m`.

C-CAPT (Turpin, Michael & Kumar, "CAPT: Concurrent assignment and planning of trajectories
for multiple robots", IJRR 33(1), 2014). The condition relied on here: every pair of start
positions and every pair of (assigned) goal positions is more than ``Δ = 2√2·R`` apart, ``R``
the radius of a drone. Under an assignment minimising the sum of squared distances, all
drones move on straight lines ``x_i(β) = (1 − β)·s_i + β·g_π(i)`` with one common
``β(t) ∈ [0, 1]`` (start together, finish together, constant velocity each). Then no two
drones come closer than ``2R``: optimality under the exchange of two goals gives
``(s_i − s_j)·(g_i − g_j) ≥ 0``, hence ``‖x_i(β) − x_j(β)‖² ≥ (1 − β)²‖s_i − s_j‖² +
β²‖g_i − g_j‖² ≥ Δ²/2 > (2R)²``. The argument needs only that no swap of two drones' goals
lowers the cost, which the ``"front"`` and ``"best"`` rules keep (a swap does not change the
set of slots in use). It is a statement about that synchronized motion, not about the
agents' actual flight (which chases a moving slot with limited acceleration); the safety
layer stays in charge of separation.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial.distance import pdist

SubsetRule = Literal["front", "best"]
APEX_SLOT = 0


def squared_distances_m2(positions_m: np.ndarray, slots_m: np.ndarray) -> np.ndarray:
    """``C[i, a] = ‖positions_m[i] − slots_m[a]‖²``, shape ``(n, m)``, for ``(n, k)`` and
    ``(m, k)`` points in one frame."""
    p = np.asarray(positions_m, dtype=float)
    s = np.asarray(slots_m, dtype=float)
    d = p[:, None, :] - s[None, :, :]
    sq: np.ndarray = np.einsum("ijk,ijk->ij", d, d)
    return sq


def assign_cost_matrix(cost_m2: np.ndarray, subset: SubsetRule = "front") -> np.ndarray:
    """Slot of each drone minimising ``Σ_i cost_m2[i, slot_of_drone[i]]``, ``cost_m2``
    ``(n, m)``, ``m >= n``, with slot 0 filled and the ``subset`` rule of the module
    docstring. Returns ``slot_of_drone`` ``(n,)`` (int, distinct)."""
    cost = np.asarray(cost_m2, dtype=float)
    n, m = cost.shape
    if m < n:
        raise ValueError(f"{n} drones but only {m} slots")
    if n == 0:
        return np.zeros(0, dtype=int)
    if subset == "front" or n == m:
        _, cols = linear_sum_assignment(cost[:, :n])
        slot_of_drone: np.ndarray = cols.astype(int)
        return slot_of_drone
    if subset != "best":
        raise ValueError(f"unknown subset rule {subset!r}")
    scale = float(np.ptp(cost)) + 1.0
    biased = cost + (1e-12 * scale) * np.arange(m)[None, :]
    # Any assignment without slot 0 improves by moving one drone onto it: more than
    # ``scale`` is subtracted, and no cost difference exceeds ``ptp(cost)``.
    biased[:, APEX_SLOT] -= 2.0 * scale
    _, cols = linear_sum_assignment(biased)
    slot_of_drone = cols.astype(int)
    return slot_of_drone


def assign_slots(
    positions_ne_m: np.ndarray, slots_ne_m: np.ndarray, subset: SubsetRule = "front"
) -> tuple[np.ndarray, float]:
    """The optimal (least squares) slot of each drone, apex always filled.

    ``positions_ne_m`` ``(n, 2)``, ``slots_ne_m`` ``(m, 2)``, ``m >= n``, one frame (north,
    east, metres); slots in priority order, slot 0 the apex. Returns ``(slot_of_drone (n,),
    cost_m2)`` with ``cost_m2 = Σ_i ‖x_i − v_slot_of_drone[i]‖²``. See the module docstring
    for ``subset``.
    """
    cost = squared_distances_m2(positions_ne_m, slots_ne_m)
    slot_of = assign_cost_matrix(cost, subset)
    return slot_of, float(cost[np.arange(len(slot_of)), slot_of].sum())


def assignment_cost_m2(
    positions_ne_m: np.ndarray, slots_ne_m: np.ndarray, slot_of_drone: np.ndarray
) -> float:
    """``Σ_i ‖x_i − v_slot_of_drone[i]‖²`` for ``(n, 2)`` positions and ``(m, 2)`` slots."""
    p = np.asarray(positions_ne_m, dtype=float)
    s = np.asarray(slots_ne_m, dtype=float)[np.asarray(slot_of_drone, dtype=int)]
    return float(((p - s) ** 2).sum())


def active_slots_fr_m(slots_fr_m: np.ndarray, n: int) -> np.ndarray:
    """The model for ``n`` drones under the ``"front"`` rule: the first ``n`` slots, shape
    ``(n, 2)`` (forward, right), re-centred on their own centroid so that the desired swarm
    centroid stays the reference point of the TShape. ``n = 0`` gives ``(0, 2)``."""
    slots = np.asarray(slots_fr_m, dtype=float)
    if n > len(slots):
        raise ValueError(f"{n} drones but only {len(slots)} slots")
    front = slots[:n]
    return front - front.mean(axis=0) if n else front.copy()


def recentred_slots_fr_m(slots_fr_m: np.ndarray, slot_of_drone: np.ndarray) -> np.ndarray:
    """All ``(m, 2)`` slots shifted so that the centroid of the slots in use (those in
    ``slot_of_drone``) is the origin: the model for the ``"best"`` rule after a loss."""
    slots = np.asarray(slots_fr_m, dtype=float)
    used = np.asarray(slot_of_drone, dtype=int)
    return slots - slots[used].mean(axis=0) if len(used) else slots.copy()


def leader_after_assignment(slot_of_drone: np.ndarray, apex_slot: int = APEX_SLOT) -> int | None:
    """Index of the drone that holds the apex slot (the leader), ``None`` if it is empty."""
    hits = np.flatnonzero(np.asarray(slot_of_drone) == apex_slot)
    return int(hits[0]) if len(hits) else None


# --- C-CAPT ---------------------------------------------------------------------------------


def ccapt_separation_m(radius_m: float) -> float:
    """The C-CAPT spacing ``Δ = 2√2·R`` that starts and goals must exceed pairwise."""
    return 2.0 * math.sqrt(2.0) * radius_m


def ccapt_condition_holds(starts_m: np.ndarray, goals_m: np.ndarray, radius_m: float) -> bool:
    """True if every two starts ``(n, k)`` and every two goals ``(m, k)`` are more than
    ``2√2·radius_m`` apart (Turpin, Michael & Kumar 2014). Pass the goals in use (the
    assigned slots) or all slots; the latter is the stronger check."""
    delta = ccapt_separation_m(radius_m)
    for pts in (np.asarray(starts_m, dtype=float), np.asarray(goals_m, dtype=float)):
        if len(pts) >= 2 and float(pdist(pts).min()) <= delta:
            return False
    return True


def synchronized_min_distance_m(starts_m: np.ndarray, ends_m: np.ndarray) -> float:
    """Smallest distance between any two drones moving on straight lines from ``starts_m``
    ``(n, k)`` to ``ends_m`` ``(n, k)`` (row i to row i) with one common progress ``β ∈ [0,
    1]``: ``x_i(β) = (1 − β)·s_i + β·e_i``. Exact (the squared distance of a pair is a
    quadratic in β). ``inf`` for fewer than two drones."""
    s = np.asarray(starts_m, dtype=float)
    e = np.asarray(ends_m, dtype=float)
    n = len(s)
    if n < 2:
        return math.inf
    i, j = np.triu_indices(n, k=1)
    a = s[i] - s[j]  # relative position at β = 0
    dv = (e[i] - e[j]) - a  # its change from β = 0 to 1
    dv2 = np.einsum("pk,pk->p", dv, dv)
    with np.errstate(invalid="ignore", divide="ignore"):
        beta = np.where(dv2 > 0.0, -np.einsum("pk,pk->p", a, dv) / dv2, 0.0)
    beta = np.clip(beta, 0.0, 1.0)
    rel = a + beta[:, None] * dv
    return float(np.sqrt(np.einsum("pk,pk->p", rel, rel).min()))
