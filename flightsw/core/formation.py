"""Formation models: slot offsets in the formation's (forward, right) frame.

A formation is an ``(n, 2)`` array of (forward_m, right_m) offsets. Slot 0 is the apex (the
leader's slot); the others follow in order of distance behind it. Offsets are returned
relative to the slots' centroid, so the formation's reference point is the swarm centroid
(the paper's "centroid-based" registration): ``TShape`` places that centroid on the route.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np
from scipy.spatial.distance import pdist


class FormationSpec(Protocol):
    # Read-only members, so that a frozen config with a ``Literal`` formation name matches.
    @property
    def size(self) -> int: ...
    @property
    def formation(self) -> str: ...
    @property
    def slots_fr_m(self) -> list[list[float]] | None: ...
    @property
    def spacing_m(self) -> float: ...


def v_slots_fr_m(n: int, spacing_m: float) -> np.ndarray:
    """A V: apex in front, wings alternating right and left, each drone ``spacing_m`` from
    its neighbour on the wing at 45 degrees behind it. Shape ``(n, 2)``, apex at (0, 0)."""
    d = spacing_m / math.sqrt(2.0)
    slots = [(0.0, 0.0)]
    rank = 1
    while len(slots) < n:
        for side in (1.0, -1.0):
            if len(slots) < n:
                slots.append((-rank * d, side * rank * d))
        rank += 1
    return np.asarray(slots, dtype=float)


def v2_slots_fr_m(n: int, spacing_m: float) -> np.ndarray:
    """A two-layer V (the paper's 8-drone formation): an outer V and an inner V nested in
    its gap, starting two ranks behind the apex. Every slot is at least ``spacing_m`` from
    every other. For n = 8: apex, two outer pairs and an inner V of three."""
    d = spacing_m / math.sqrt(2.0)
    ranks = n + 2
    outer = [(-r * d, s * r * d) for r in range(ranks) for s in ((1.0, -1.0) if r else (1.0,))]
    inner = [
        (-(2 + r) * d, s * r * d) for r in range(ranks) for s in ((1.0, -1.0) if r else (1.0,))
    ]
    # Front to back; on one rank, the slot nearest the axis first, then right before left.
    candidates = sorted(
        {(f + 0.0, r + 0.0) for f, r in outer + inner}, key=lambda p: (-p[0], abs(p[1]), -p[1])
    )
    return np.asarray(candidates[:n], dtype=float)


def line_slots_fr_m(n: int, spacing_m: float) -> np.ndarray:
    """Abreast, across the direction of travel; the middle drone is the apex."""
    offsets = sorted(range(n), key=lambda i: (abs(i - (n - 1) / 2), -i))
    return np.asarray([(0.0, (i - (n - 1) / 2) * spacing_m) for i in offsets], dtype=float)


def echelon_slots_fr_m(n: int, spacing_m: float) -> np.ndarray:
    """Echelon right: each drone ``spacing_m`` behind the one before it and to its right, at
    45 degrees; the front one is the apex."""
    d = spacing_m / math.sqrt(2.0)
    return np.asarray([(-i * d, i * d) for i in range(n)], dtype=float)


def column_slots_fr_m(n: int, spacing_m: float) -> np.ndarray:
    """In file, one behind the other."""
    return np.asarray([(-i * spacing_m, 0.0) for i in range(n)], dtype=float)


def grid_slots_fr_m(n: int, spacing_m: float) -> np.ndarray:
    """Rows of ``ceil(sqrt(n))`` abreast, front row first, centred on the route."""
    cols = math.ceil(math.sqrt(n))
    slots = []
    for i in range(n):
        row, col = divmod(i, cols)
        in_row = min(cols, n - row * cols)
        slots.append((-row * spacing_m, (col - (in_row - 1) / 2) * spacing_m))
    return np.asarray(slots, dtype=float)


_GENERATORS = {
    "v": v_slots_fr_m,
    "v2": v2_slots_fr_m,
    "line": line_slots_fr_m,
    "echelon": echelon_slots_fr_m,
    "column": column_slots_fr_m,
    "grid": grid_slots_fr_m,
}


def formation_slots_fr_m(swarm: FormationSpec) -> np.ndarray:
    """The model slots of a swarm config, relative to their centroid. Shape ``(m, 2)`` with
    ``m >= swarm.size`` (explicit slots may outnumber the drones; the first ``size`` are the
    formation, centred on their own centroid)."""
    if swarm.slots_fr_m is not None:
        slots = np.asarray(swarm.slots_fr_m, dtype=float)
    else:
        slots = _GENERATORS[swarm.formation](swarm.size, swarm.spacing_m)
    centred: np.ndarray = slots - slots[: swarm.size].mean(axis=0)
    return centred


def min_pairwise_distance_m(points: np.ndarray) -> float:
    """Smallest distance between any two rows of ``points`` (inf for fewer than two)."""
    if len(points) < 2:
        return math.inf
    return float(pdist(points).min())
