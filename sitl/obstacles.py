"""The true obstacles: discs moving at constant velocity in the swarm frame."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from flightsw.core.config import ObstacleConfig


@dataclass(frozen=True)
class ObstacleWorld:
    start_ne_m: np.ndarray  # (k, 2)
    velocity_ne_m_s: np.ndarray  # (k, 2)
    radii_m: np.ndarray  # (k,)

    @classmethod
    def from_config(cls, obstacles: Sequence[ObstacleConfig]) -> ObstacleWorld:
        return cls(
            np.asarray([o.start_ne_m for o in obstacles], dtype=float).reshape(-1, 2),
            np.asarray([o.velocity_ne_m_s for o in obstacles], dtype=float).reshape(-1, 2),
            np.asarray([o.radius_m for o in obstacles], dtype=float),
        )

    def __len__(self) -> int:
        return len(self.radii_m)

    def positions_ne_m(self, t_s: float) -> np.ndarray:
        """Centres at time ``t_s``, ``(k, 2)``."""
        return self.start_ne_m + self.velocity_ne_m_s * t_s
