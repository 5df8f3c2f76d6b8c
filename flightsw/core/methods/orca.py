"""orca, the reactive baseline: no plans; each vehicle steers toward its fixed slot with
ORCA (RVO2) against its peers and the tracked obstacles."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flightsw.core.methods.base import FormationMethod, Tick
from flightsw.core.orca import OrcaParams, orca_target


@dataclass(frozen=True)
class Orca(FormationMethod):
    params: OrcaParams
    name = "orca"
    makes_plans = False

    def steer(
        self, tick: Tick, target_ne: np.ndarray, target_vel_ne: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        mission = tick.state.mission
        return orca_target(
            tick.own_ne, tick.own_vel, target_ne, target_vel_ne, tick.live.values(),
            tick.confirmed, tick.t_s, mission.min_separation_m, mission.max_speed_m_s,
            self.params,
        )  # fmt: skip
