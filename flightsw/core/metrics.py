"""Figures of merit of a formation, as the paper defines them."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy.optimize import linear_sum_assignment


def d_rms_m(positions_m: np.ndarray, model_slots_m: np.ndarray) -> float:
    """The paper's formation disturbance: ``sqrt(sum_i (d_c,i - d_i)^2)``.

    ``d_i`` is drone i's distance to the swarm's current centroid, ``d_c,i`` the distance of
    drone i's slot to the centroid of the golden model. ``positions_m`` ``(n, 2)`` and
    ``model_slots_m`` ``(n, 2)`` (horizontal) correspond row by row (drone i holds slot i).
    Invariant to the formation's translation and rotation.
    """
    model = np.asarray(model_slots_m, dtype=float)
    radii = np.hypot(*(model - model.mean(axis=0)).T)
    return d_rms_from_radii_m(np.asarray(positions_m, dtype=float).tolist(), radii.tolist())


def d_rms_from_radii_m(
    points_m: Sequence[Sequence[float]], model_radii_m: Sequence[float]
) -> float:
    """:func:`d_rms_m` with the golden model's distances to its centroid (d_c) given.

    Plain Python on purpose: it runs every tick on every vehicle for a handful of points,
    where NumPy's per-call overhead would dominate.
    """
    if len(points_m) != len(model_radii_m):
        raise ValueError(f"{len(points_m)} points against {len(model_radii_m)} model radii")
    sum_n = sum_e = 0.0
    for p in points_m:
        sum_n += p[0]
        sum_e += p[1]
    cx, cy = sum_n / len(points_m), sum_e / len(points_m)
    total = 0.0
    for p, r in zip(points_m, model_radii_m):  # noqa: B905 (lengths checked above)
        total += (r - math.hypot(p[0] - cx, p[1] - cy)) ** 2
    return math.sqrt(total)


def slot_errors_m(positions_m: np.ndarray, slots_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance of each drone to its slot under the optimal (least squares) assignment.

    Drones are identical, so whoever is nearest takes the slot. Returns ``(errors (n,),
    slot_of_drone (n,))`` for ``positions_m`` ``(n, k)`` and ``slots_m`` ``(m, k)``, m >= n.
    """
    pos = np.asarray(positions_m, dtype=float)
    slots = np.asarray(slots_m, dtype=float)
    cost = ((pos[:, None, :] - slots[None, :, :]) ** 2).sum(axis=2)
    rows, cols = linear_sum_assignment(cost)  # rows == arange(n) when n <= m
    return np.sqrt(cost[rows, cols]), cols
