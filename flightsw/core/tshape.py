"""The TShape: the formation's slots placed in the swarm frame.

The swarm frame is a local NED frame (metres) at the mission's geodetic origin. A TShape is the
model slots (forward, right offsets about the formation centroid) rotated to a heading and
translated to a reference point, which is the desired swarm centroid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def heading_rad(from_ne_m: np.ndarray, to_ne_m: np.ndarray) -> float:
    """Heading of the direction from one point to another, radians clockwise from north."""
    d = np.asarray(to_ne_m, dtype=float) - np.asarray(from_ne_m, dtype=float)
    return math.atan2(d[1], d[0])


def fr_to_ne(offsets_fr_m: np.ndarray, heading_rad: float) -> np.ndarray:
    """Rotate (forward, right) offsets ``(..., 2)`` into (north, east) at ``heading_rad``."""
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    f = offsets_fr_m[..., 0]
    r = offsets_fr_m[..., 1]
    return np.stack([c * f - s * r, s * f + c * r], axis=-1)


def ne_to_fr(offsets_ne_m: np.ndarray, heading_rad: float) -> np.ndarray:
    """Inverse of :func:`fr_to_ne`."""
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    n = offsets_ne_m[..., 0]
    e = offsets_ne_m[..., 1]
    return np.stack([c * n + s * e, -s * n + c * e], axis=-1)


@dataclass(frozen=True)
class TShape:
    """Model slots ``(m, 2)`` (forward, right, about their centroid) placed at a reference.

    ``reference_ne_m`` is the desired centroid, ``heading_rad`` the direction of travel.
    """

    slots_fr_m: np.ndarray
    reference_ne_m: np.ndarray
    heading_rad: float

    def slots_ne_m(self) -> np.ndarray:
        """Slot positions in the swarm frame, ``(m, 2)`` north, east."""
        offsets_ne_m = fr_to_ne(self.slots_fr_m, self.heading_rad)
        slots: np.ndarray = np.asarray(self.reference_ne_m) + offsets_ne_m
        return slots

    def slot_ne_m(self, index: int) -> np.ndarray:
        """One slot's position in the swarm frame, ``(2,)``."""
        offset_ne_m = fr_to_ne(self.slots_fr_m[index], self.heading_rad)
        slot: np.ndarray = np.asarray(self.reference_ne_m) + offset_ne_m
        return slot


def spawn_positions_ne_m(
    slots_fr_m: np.ndarray,
    start_ne_m: np.ndarray,
    goal_ne_m: np.ndarray,
    jitter_m: float = 0.0,
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """Where vehicles start: their slots at the route's start, facing the goal, each moved
    by up to ``jitter_m`` in a random direction (the paper spawns "near" the formation).
    ``(n, 2)`` north, east in the swarm frame."""
    shape = TShape(slots_fr_m, np.asarray(start_ne_m, float), heading_rad(start_ne_m, goal_ne_m))
    pos = shape.slots_ne_m()
    if jitter_m > 0.0:
        rng = rng if rng is not None else np.random.default_rng(0)
        ang = rng.uniform(0.0, 2.0 * math.pi, len(pos))
        rad = jitter_m * np.sqrt(rng.uniform(0.0, 1.0, len(pos)))
        pos = pos + np.stack([rad * np.cos(ang), rad * np.sin(ang)], axis=1)
    return pos
