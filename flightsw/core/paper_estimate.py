"""The paper's own obstacle-motion estimate, equations (1)–(3), kept beside the filter.

From a range ``d_0`` (at ``t_0``) and a later range ``d_1`` (at ``t_1``) to the same obstacle
seen by the same vehicle:

    (1) d_UAV = v (t_1 − t_0)          distance the vehicle travelled
    (2) d_obs = d_0 − d_UAV − d_1      distance the obstacle travelled meanwhile
    (3) v_obs = d_obs / Δt

We take ``v`` as the vehicle's speed along the line of sight to the obstacle (the paper draws
the vehicle flying straight at it, where the two are equal; for an obstacle off the nose the
full speed would book the vehicle's sideways motion to the obstacle).

Window: the paper differences two successive returns. At 10 Hz and 0.2 m of range noise that
is σ ≈ √2 · 0.2 / 0.1 ≈ 2.8 m/s from the noise alone, so by default we difference the latest
return against the latest one at least ``window_s`` older (``SensorConfig.paper_window_s``,
1 s: σ ≈ 0.28 m/s), with (1) summed return by return over the window (``v`` of each return
times the time since the one before), which is (2) of each consecutive pair added up: the
ranges in between cancel. A window at or under the scan interval is the consecutive form as
written. Until a vehicle has returns that far apart the estimate is unknown.

Sign: with (2) as written, an obstacle closing on the vehicle gives ``d_obs > 0``. The paper's
prose calls a *negative* V_obs "coming towards the UAV"; the equation and the prose disagree,
and we follow the equation: ``v_obs > 0`` approaching, ``< 0`` receding, ``|v_obs|`` under a
small threshold stationary. ``−v_obs`` is the obstacle's speed along the line of sight away
from the vehicle (averaged over the window); as a velocity vector (to compare with the
filter) the estimate is radial only: ``−v_obs`` along the line of sight.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from enum import StrEnum

import msgspec

from flightsw.core.messages import DetectionMsg

STATIONARY_SPEED_M_S = 0.3


class Motion(StrEnum):
    UNKNOWN = "unknown"
    STATIONARY = "stationary"
    APPROACHING = "approaching"
    RECEDING = "receding"


WINDOW_TOLERANCE_S = 1e-6
"""A return this much short of the window still spans it (float time stamps)."""


class PaperEstimate(msgspec.Struct, frozen=True):
    """The latest return from one observer and what equations (1)–(3) made of it (a
    struct: every vehicle makes one per return it takes in)."""

    t_s: float
    range_m: float
    los_ne: tuple[float, float]
    """Unit line of sight from the observer to the obstacle."""
    d_uav_m: float = math.nan
    d_obs_m: float = math.nan
    v_obs_m_s: float = math.nan
    motion: Motion = Motion.UNKNOWN
    dt_s: float = math.nan
    """The Δt of (3): from the return differenced against to the latest."""
    history: tuple[tuple[float, float, float], ...] = ()
    """The returns the next window may reach back to, oldest first: ``(t_s, range_m,
    travelled_m)``, ``travelled_m`` the sum of (1) since the first of them."""

    @property
    def radial_speed_m_s(self) -> float:
        """The obstacle's speed along the line of sight, away from the observer (``−v_obs``)."""
        return -self.v_obs_m_s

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


def paper_estimate(
    previous: PaperEstimate | None, det: DetectionMsg, window_s: float = 0.0
) -> PaperEstimate:
    """Equations (1)–(3) from the new detection ``det`` back to the latest earlier return of
    the same observer at least ``window_s`` older (0: the one before, the paper's form)."""
    los = (math.cos(det.bearing_rad), math.sin(det.bearing_rad))
    if previous is None or det.t_s <= previous.t_s:
        return PaperEstimate(det.t_s, det.range_m, los, history=((det.t_s, det.range_m, 0.0),))
    history = previous.history or ((previous.t_s, previous.range_m, 0.0),)
    v_los = det.observer_vel_ne_m_s[0] * los[0] + det.observer_vel_ne_m_s[1] * los[1]
    travelled = history[-1][2] + v_los * (det.t_s - previous.t_s)
    samples = (*history, (det.t_s, det.range_m, travelled))
    latest_start = det.t_s - window_s + WINDOW_TOLERANCE_S
    start = next(
        (i for i in range(len(history) - 1, -1, -1) if history[i][0] <= latest_start), None
    )
    if start is None:  # no return a window old yet
        return PaperEstimate(det.t_s, det.range_m, los, history=samples)
    t0, d0, travelled0 = history[start]
    dt = det.t_s - t0
    d_uav = travelled - travelled0  # (1), return by return
    d_obs = d0 - d_uav - det.range_m  # (2)
    v_obs = d_obs / dt  # (3)
    kept = tuple((t, d, x - travelled0) for t, d, x in samples[start:])
    return PaperEstimate(det.t_s, det.range_m, los, d_uav, d_obs, v_obs, classify(v_obs), dt, kept)


def filter_motion(
    obstacle_ne_m: tuple[float, float] | list[float],
    obstacle_vel_ne_m_s: tuple[float, float] | list[float],
    observer_ne_m: Sequence[float],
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
