"""The error of each vehicle's own state estimate (GNSS-grade position, velocity).

Position: a first-order Gauss-Markov process per horizontal axis (standard deviation
``position_noise_m``, correlation time ``position_noise_tau_s``; white when that is 0), the
slowly wandering error of a GNSS-aided estimate. Velocity: white, ``velocity_noise_m_s``.
Vertical errors are left out: planning is horizontal. Seeded, so a run is deterministic.
"""

from __future__ import annotations

import math

import numpy as np

from flightsw.core.config import SimConfig


class StateError:
    """Estimate minus truth for ``n`` vehicles, advanced one control tick at a time."""

    def __init__(self, config: SimConfig, n: int, rng: np.random.Generator) -> None:
        self.config = config
        self._rng = rng
        self.pos_ned_m = np.zeros((n, 3))
        self.vel_ned_m_s = np.zeros((n, 3))
        self._started = False

    @property
    def enabled(self) -> bool:
        return self.config.position_noise_m > 0.0 or self.config.velocity_noise_m_s > 0.0

    def advance(self, dt_s: float) -> None:
        """Draw the errors of the next tick (the first call draws the stationary state)."""
        cfg, n = self.config, len(self.pos_ned_m)
        sigma = cfg.position_noise_m
        if sigma > 0.0:
            tau = cfg.position_noise_tau_s
            phi = math.exp(-dt_s / tau) if tau > 0.0 and self._started else 0.0
            draw = self._rng.standard_normal((n, 2))
            self.pos_ned_m[:, :2] = (
                phi * self.pos_ned_m[:, :2] + sigma * math.sqrt(1.0 - phi * phi) * draw
            )
        if cfg.velocity_noise_m_s > 0.0:
            self.vel_ned_m_s[:, :2] = cfg.velocity_noise_m_s * self._rng.standard_normal((n, 2))
        self._started = True
