"""The true obstacles: discs moving at constant velocity in the swarm frame, each possibly
changing its velocity once; vertical cylinders when they span only some altitudes."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import cast

import numpy as np

from flightsw.core.config import ObstacleConfig


@dataclass(frozen=True)
class ObstacleWorld:
    start_ne_m: np.ndarray  # (k, 2)
    initial_velocity_ne_m_s: np.ndarray  # (k, 2)
    radii_m: np.ndarray  # (k,)
    change_at_s: np.ndarray  # (k,) inf when the velocity never changes
    velocity_after_ne_m_s: np.ndarray  # (k, 2)
    bands_m: np.ndarray | None = None
    """``(k, 2)``: the altitudes each spans, bottom and top (m up); ±inf for one that spans
    every altitude. None: all do."""

    @classmethod
    def from_config(cls, obstacles: Sequence[ObstacleConfig]) -> ObstacleWorld:
        v0 = np.asarray([o.velocity_ne_m_s for o in obstacles], dtype=float).reshape(-1, 2)
        after = [o.velocity_after_ne_m_s or o.velocity_ne_m_s for o in obstacles]
        return cls(
            np.asarray([o.start_ne_m for o in obstacles], dtype=float).reshape(-1, 2),
            v0,
            np.asarray([o.radius_m for o in obstacles], dtype=float),
            np.asarray(
                [np.inf if o.change_at_s is None else o.change_at_s for o in obstacles], float
            ),
            np.asarray(after, dtype=float).reshape(-1, 2),
            np.asarray(
                [o.altitude_band_m or [-np.inf, np.inf] for o in obstacles], dtype=float
            ).reshape(-1, 2)
            if any(o.altitude_band_m is not None for o in obstacles)
            else None,
        )

    def __len__(self) -> int:
        return len(self.radii_m)

    def positions_ne_m(self, t_s: float) -> np.ndarray:
        """Centres at time ``t_s``, ``(k, 2)``, read-only (the last instant asked for is
        kept: the sensor, the referee and the scorer all ask for it)."""
        last = self.__dict__.get("_last_positions")
        if last is not None and last[0] == t_s:
            return cast(np.ndarray, last[1])
        before = np.minimum(t_s, self.change_at_s)[:, None]
        after = np.maximum(0.0, t_s - self.change_at_s)[:, None]
        pos = (
            self.start_ne_m + self.initial_velocity_ne_m_s * before
            + self.velocity_after_ne_m_s * after
        )  # fmt: skip
        pos.flags.writeable = False
        self.__dict__["_last_positions"] = (t_s, pos)
        return pos

    def velocities_ne_m_s(self, t_s: float) -> np.ndarray:
        """Velocities at time ``t_s``, ``(k, 2)``."""
        changed = (t_s >= self.change_at_s)[:, None]
        return np.where(changed, self.velocity_after_ne_m_s, self.initial_velocity_ne_m_s)
