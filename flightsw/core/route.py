"""The route's reference motion: where the desired swarm centroid is at each time.

The reference moves along the straight segment from start to goal with a trapezoidal speed
profile (accelerate at ``accel_m_s2`` to ``cruise_speed_m_s``, cruise, decelerate to stop at
the goal), or a triangular one when the segment is too short to reach cruise speed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import cast

import numpy as np

_Reference = tuple[float, tuple[np.ndarray, np.ndarray]]
"""A route time and the reference position and velocity then."""


@dataclass(frozen=True)
class RouteProfile:
    start_ne_m: np.ndarray
    goal_ne_m: np.ndarray
    cruise_speed_m_s: float
    accel_m_s2: float

    @cached_property
    def length_m(self) -> float:
        return float(np.linalg.norm(np.asarray(self.goal_ne_m) - np.asarray(self.start_ne_m)))

    @cached_property
    def direction_ne(self) -> np.ndarray:
        d = np.asarray(self.goal_ne_m, float) - np.asarray(self.start_ne_m, float)
        unit: np.ndarray = d / np.linalg.norm(d)
        return unit

    @cached_property
    def peak_speed_m_s(self) -> float:
        return min(self.cruise_speed_m_s, math.sqrt(self.accel_m_s2 * self.length_m))

    @cached_property
    def duration_s(self) -> float:
        """Time from leaving the start to stopping at the goal."""
        v = self.peak_speed_m_s
        return self.length_m / v + v / self.accel_m_s2

    def distance_m(self, tau_s: float) -> tuple[float, float]:
        """Distance along the route and speed ``tau_s`` seconds after departure."""
        a, v, total = self.accel_m_s2, self.peak_speed_m_s, self.length_m
        t_acc = v / a
        t_end = self.duration_s
        if tau_s <= 0.0:
            return 0.0, 0.0
        if tau_s >= t_end:
            return total, 0.0
        if tau_s < t_acc:
            return 0.5 * a * tau_s**2, a * tau_s
        if tau_s <= t_end - t_acc:
            return 0.5 * a * t_acc**2 + v * (tau_s - t_acc), v
        rem = t_end - tau_s
        return total - 0.5 * a * rem**2, a * rem

    def reference(self, tau_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Reference position ``(2,)`` and velocity ``(2,)`` (north, east) at ``tau_s``,
        read-only. The last answer is kept: every vehicle of a simulated swarm asks for the
        same instant, several times a step."""
        last = cast(_Reference | None, self.__dict__.get("_last_reference"))
        if last is not None and last[0] == tau_s:
            return last[1]
        s, v = self.distance_m(tau_s)
        u = self.direction_ne
        pos, vel = self._start + s * u, v * u
        pos.flags.writeable = vel.flags.writeable = False
        self.__dict__["_last_reference"] = (tau_s, (pos, vel))
        return pos, vel

    @cached_property
    def _start(self) -> np.ndarray:
        return np.asarray(self.start_ne_m, float)
