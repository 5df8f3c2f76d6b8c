"""Encounters: a scenario's swarm on a straight route east, meeting one obstacle.

An encounter is given by where and when the obstacle meets the swarm, and how it moves; its
start is worked back from that. Every sweep (the variants, the leader-change sweep, the
perception benchmark) and the scenario tests build their encounters here, each drawing the
meeting in its own way.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import msgspec
import numpy as np

from flightsw.core.config import ObstacleConfig, Scenario


@dataclass(frozen=True)
class Encounter:
    """One obstacle, as it meets the swarm. Swarm frame (north, east) metres."""

    meet_ne_m: tuple[float, float]
    """Where the obstacle is at ``meet_s``."""
    meet_s: float
    """Mission time of the meeting."""
    velocity_ne_m_s: tuple[float, float]
    radius_m: float

    def start_ne_m(self) -> np.ndarray:
        """Where the obstacle starts (mission time 0), moving at constant velocity."""
        return np.asarray(self.meet_ne_m, float) - np.asarray(self.velocity_ne_m_s) * self.meet_s

    def obstacle(self) -> ObstacleConfig:
        start = self.start_ne_m()
        return obstacle_config(start, self.velocity_ne_m_s, self.radius_m)


def obstacle_config(
    start_ne_m: Sequence[float] | np.ndarray, velocity_ne_m_s: Sequence[float], radius_m: float
) -> ObstacleConfig:
    return ObstacleConfig(
        start_ne_m=[float(start_ne_m[0]), float(start_ne_m[1])],
        velocity_ne_m_s=[float(velocity_ne_m_s[0]), float(velocity_ne_m_s[1])],
        radius_m=float(radius_m),
    )


def on_route(
    base: Scenario,
    route_m: float,
    obstacles: Sequence[ObstacleConfig],
    *,
    time_limit_s: float | None = None,
    name: str | None = None,
    size: int | None = None,
) -> Scenario:
    """``base`` flown ``route_m`` east of its start against ``obstacles`` (replacing its
    own); optionally with another time limit, name or swarm size."""
    start = np.asarray(base.mission.start_ne_m, float)
    goal = start + np.array([0.0, route_m])
    mission = msgspec.structs.replace(base.mission, goal_ne_m=[float(goal[0]), float(goal[1])])
    if time_limit_s is not None:
        mission = msgspec.structs.replace(mission, time_limit_s=time_limit_s)
    swarm = base.swarm if size is None else msgspec.structs.replace(base.swarm, size=size)
    return msgspec.structs.replace(
        base,
        name=base.name if name is None else name,
        swarm=swarm,
        mission=mission,
        obstacles=list(obstacles),
    )
