"""The paper's own obstacle-motion estimate, equations (1)–(3), kept beside the filter.

From two successive ranges ``d_0`` (at ``t_0``) and ``d_1`` (at ``t_1``) to the same obstacle
seen by the same vehicle:

    (1) d_UAV = v (t_1 − t_0)          distance the vehicle travelled
    (2) d_obs = d_0 − d_UAV − d_1      distance the obstacle travelled meanwhile
    (3) v_obs = d_obs / Δt

We take ``v`` as the vehicle's speed along the line of sight to the obstacle (the paper draws
the vehicle flying straight at it, where the two are equal; for an obstacle off the nose the
full speed would book the vehicle's sideways motion to the obstacle).

Sign: with (2) as written, an obstacle closing on the vehicle gives ``d_obs > 0``. The paper's
prose calls a *negative* V_obs "coming towards the UAV"; the equation and the prose disagree,
and we follow the equation: ``v_obs > 0`` approaching, ``< 0`` receding, ``|v_obs|`` under a
small threshold stationary. As a velocity vector (to compare with the filter) the estimate is
radial only: ``−v_obs`` along the line of sight from the vehicle to the obstacle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

from flightsw.core.messages import DetectionMsg

STATIONARY_SPEED_M_S = 0.3


class Motion(StrEnum):
    UNKNOWN = "unknown"
    STATIONARY = "stationary"
    APPROACHING = "approaching"
    RECEDING = "receding"


@dataclass(frozen=True)
class PaperEstimate:
    """The latest return from one observer and what equations (1)–(3) made of it."""

    t_s: float
    range_m: float
    los_ne: tuple[float, float]
    """Unit line of sight from the observer to the obstacle."""
    d_uav_m: float = math.nan
    d_obs_m: float = math.nan
    v_obs_m_s: float = math.nan
    motion: Motion = Motion.UNKNOWN

    @property
    def velocity_ne_m_s(self) -> tuple[float, float]:
        """The estimate as a velocity vector (radial only)."""
        return (-self.v_obs_m_s * self.los_ne[0], -self.v_obs_m_s * self.los_ne[1])


def classify(v_obs_m_s: float, threshold_m_s: float = STATIONARY_SPEED_M_S) -> Motion:
    if not math.isfinite(v_obs_m_s):
        return Motion.UNKNOWN
    if abs(v_obs_m_s) <= threshold_m_s:
        return Motion.STATIONARY
    return Motion.APPROACHING if v_obs_m_s > 0.0 else Motion.RECEDING


def paper_estimate(previous: PaperEstimate | None, det: DetectionMsg) -> PaperEstimate:
    """Equations (1)–(3) between ``previous`` and the new detection ``det``."""
    los = (math.cos(det.bearing_rad), math.sin(det.bearing_rad))
    if previous is None or det.t_s <= previous.t_s:
        return PaperEstimate(det.t_s, det.range_m, los)
    dt = det.t_s - previous.t_s
    v_los = det.observer_vel_ne_m_s[0] * los[0] + det.observer_vel_ne_m_s[1] * los[1]
    d_uav = v_los * dt  # (1)
    d_obs = previous.range_m - d_uav - det.range_m  # (2)
    v_obs = d_obs / dt  # (3)
    return PaperEstimate(det.t_s, det.range_m, los, d_uav, d_obs, v_obs, classify(v_obs))


def filter_motion(
    obstacle_ne_m: tuple[float, float] | list[float],
    obstacle_vel_ne_m_s: tuple[float, float] | list[float],
    observer_ne_m: tuple[float, float] | list[float],
    threshold_m_s: float = STATIONARY_SPEED_M_S,
) -> Motion:
    """The same three-way classification from a filtered state, relative to an observer."""
    dn = obstacle_ne_m[0] - observer_ne_m[0]
    de = obstacle_ne_m[1] - observer_ne_m[1]
    dist = math.hypot(dn, de)
    speed = math.hypot(*obstacle_vel_ne_m_s)
    if speed <= threshold_m_s or dist == 0.0:
        return Motion.STATIONARY
    radial = (obstacle_vel_ne_m_s[0] * dn + obstacle_vel_ne_m_s[1] * de) / dist
    return Motion.APPROACHING if radial < 0.0 else Motion.RECEDING
