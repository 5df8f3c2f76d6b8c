"""All vehicles of one mock process, flown by one vectorised dynamics model."""

from __future__ import annotations

import numpy as np

from sitl.dynamics import Multicopter, MulticopterParams, MulticopterState
from sitl.mock_autopilot.vehicle import Vehicle


class Fleet:
    """Steps every vehicle's logic and the shared :class:`Multicopter` model together.

    Vehicle ``i`` is row ``i`` of the model's arrays; its ``pos``/``vel``/``acc`` are views
    of the current state's rows, refreshed after every step.
    """

    def __init__(self, vehicles: list[Vehicle], base: MulticopterParams | None = None) -> None:
        if not vehicles:
            raise ValueError("a fleet needs at least one vehicle")
        self.vehicles = vehicles
        self.n = len(vehicles)
        self._base = base if base is not None else MulticopterParams()
        self.model = Multicopter(self._dynamics_params(), self.n)
        self.state = MulticopterState.at_rest(np.zeros((self.n, 3)))
        self._bind()

    def _dynamics_params(self) -> list[MulticopterParams]:
        return [v.params.dynamics_params(self._base) for v in self.vehicles]

    def _bind(self) -> None:
        for i, v in enumerate(self.vehicles):
            v.pos = self.state.pos_ned_m[i]
            v.vel = self.state.vel_ned_m_s[i]
            v.acc = self.state.acc_ned_m_s2[i]

    def step(self, now_s: float, dt_s: float) -> None:
        """Advance all vehicles by ``dt_s`` to ``now_s``."""
        if any(v.dynamics_dirty for v in self.vehicles):
            self.model.set_params(self._dynamics_params())
            for v in self.vehicles:
                v.dynamics_dirty = False
        pos_sp = np.empty((self.n, 3))
        vel_ff = np.empty((self.n, 3))
        acc_ff = np.empty((self.n, 3))
        for i, v in enumerate(self.vehicles):
            pos_sp[i], vel_ff[i], acc_ff[i] = v.control(now_s, dt_s)
        offboard = np.array([v.flying_offboard() for v in self.vehicles])
        self.state = self.model.step_offboard(self.state, dt_s, pos_sp, vel_ff, acc_ff, offboard)
        self._bind()
        for v in self.vehicles:
            v.after_step(now_s, dt_s)
