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
            own_ne_m=tick.own_ne,
            own_vel_ne_m_s=tick.own_vel,
            target_ne_m=target_ne,
            target_vel_ne_m_s=target_vel_ne,
            peers=tick.live.values(),
            tracks=tick.confirmed,
            t_s=tick.t_s,
            min_separation_m=mission.min_separation_m,
            max_speed_m_s=mission.max_speed_m_s,
            params=self.params,
        )
