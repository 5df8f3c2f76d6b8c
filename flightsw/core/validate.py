"""Checks every received message must pass before it reaches the decision code.

A message that fails is dropped and counted by reason; nothing here raises. Decoding errors
(bytes that are not a message at all) are the transport's to count; these are the checks of
content: finite numbers, plausible ranges, and a sender that belongs to the swarm.
"""

from __future__ import annotations

import math

import numpy as np

from flightsw.core.messages import (
    WIRE_VERSION,
    DetectionMsg,
    ObstacleEstimate,
    PlanMsg,
    StateMsg,
    plan_obstacles,
)

MAX_RANGE_M = 10_000.0
MAX_ABS_POSITION_M = 1.0e6
MAX_SPEED_M_S = 200.0
MAX_PLAN_WAYPOINTS = 400
MAX_PLAN_VEHICLES = 256
MAX_ABS_TIME_S = 1.0e7
"""Mission times (s from the epoch) beyond this either way (about four months) are
nonsense: carried forward, a finite but absurd time turns positions into infinities."""
MAX_ABS_ANGLE_RAD = 4.0 * math.pi
MAX_PLAN_STEP_S = 60.0
MAX_PLAN_OBSTACLES = 16
"""Obstacles one plan may carry (a vehicle plans for at most ``PlannerParams.max_obstacles``)."""


def _finite(*values: float) -> bool:
    # One sum instead of a test per value: NaN and inf propagate through it, and a sum
    # that overflows comes from values far outside any plausible range anyway.
    return math.isfinite(sum(values))


def check_message(msg: object, swarm_size: int, own_id: int) -> str | None:
    """``None`` when ``msg`` may be used, else the reason to drop it."""
    if not isinstance(msg, StateMsg | DetectionMsg | PlanMsg):
        return "unknown_type"
    if msg.v != WIRE_VERSION:
        return "version"
    if not 1 <= msg.sender_id <= swarm_size:
        return "unknown_sender"
    if msg.sender_id == own_id:
        return "impersonation"
    if isinstance(msg, PlanMsg):
        return _check_plan(msg, swarm_size)
    if not math.isfinite(msg.t_s):
        return "non_finite"
    if abs(msg.t_s) > MAX_ABS_TIME_S:
        return "out_of_range"
    if isinstance(msg, StateMsg):
        (pn, pe, pd), (vn, ve, vd) = msg.pos_ned_m, msg.vel_ned_m_s
        if not _finite(pn, pe, pd, vn, ve, vd) or (
            msg.go_time_s is not None and not math.isfinite(msg.go_time_s)
        ):
            return "non_finite"
        if max(abs(pn), abs(pe), abs(pd)) > MAX_ABS_POSITION_M:
            return "out_of_range"
        if math.hypot(vn, ve, vd) > MAX_SPEED_M_S:
            return "out_of_range"
        if msg.go_time_s is not None and abs(msg.go_time_s) > MAX_ABS_TIME_S:
            return "out_of_range"
        return None
    (on, oe), (vn, ve) = msg.observer_ne_m, msg.observer_vel_ne_m_s
    if not _finite(on, oe, vn, ve, msg.range_m, msg.bearing_rad, msg.left_edge_rad,
                   msg.right_edge_rad):  # fmt: skip
        return "non_finite"
    if not 0.0 < msg.range_m <= MAX_RANGE_M:
        return "bad_range"
    if max(abs(on), abs(oe)) > MAX_ABS_POSITION_M or math.hypot(vn, ve) > MAX_SPEED_M_S:
        return "out_of_range"
    angles = (msg.bearing_rad, msg.left_edge_rad, msg.right_edge_rad)
    if max(abs(a) for a in angles) > MAX_ABS_ANGLE_RAD:
        return "out_of_range"
    return _check_band(msg.altitude_band_m)


def _check_band(band: tuple[float, float] | None) -> str | None:
    """An obstacle's altitude band: finite, within the swarm's space, bottom below top."""
    if band is None:
        return None
    if not _finite(*band):
        return "non_finite"
    if max(map(abs, band)) > MAX_ABS_POSITION_M or band[0] >= band[1]:
        return "out_of_range"
    return None


def check_own_detection(msg: DetectionMsg, swarm_size: int, own_id: int) -> str | None:
    """``None`` when a return of this vehicle's own sensor (world, perception node, ADS-B)
    may be used: the checks of :func:`check_message`, the sender being this vehicle."""
    if msg.sender_id != own_id:
        return "impersonation"
    return check_message(msg, swarm_size, own_id=0)


def _check_plan(msg: PlanMsg, swarm_size: int) -> str | None:
    if not _finite(msg.score, msg.t0_s, msg.step_s):
        return "non_finite"
    if not 0.0 < msg.step_s <= MAX_PLAN_STEP_S or msg.epoch < 0 or abs(msg.t0_s) > MAX_ABS_TIME_S:
        return "out_of_range"
    if len(msg.more_obstacles) >= MAX_PLAN_OBSTACLES:
        return "bad_plan"
    for obstacle in plan_obstacles(msg):
        problem = _check_obstacle(obstacle)
        if problem is not None:
            return problem
    if not 1 <= msg.proposer_id <= swarm_size:
        return "unknown_sender"
    ids = msg.vehicle_ids
    if (
        not 1 <= len(ids) <= min(swarm_size, MAX_PLAN_VEHICLES)
        or len(set(ids)) != len(ids)
        or not all(1 <= i <= swarm_size for i in ids)
        or len(msg.waypoints_ne_m) != len(ids)
    ):
        return "bad_plan"
    try:
        wps = np.asarray(msg.waypoints_ne_m, dtype=float)
    except (ValueError, TypeError):  # ragged: vehicles with different numbers of waypoints
        return "bad_plan"
    if wps.ndim != 3 or wps.shape[2] != 2 or not 1 <= wps.shape[1] <= MAX_PLAN_WAYPOINTS:
        return "bad_plan"
    if not np.isfinite(wps).all():
        return "non_finite"
    if np.abs(wps).max() > MAX_ABS_POSITION_M:
        return "out_of_range"
    if msg.altitudes_m:
        try:
            alts = np.asarray(msg.altitudes_m, dtype=float)
        except (ValueError, TypeError):
            return "bad_plan"
        if alts.shape != wps.shape[:2]:
            return "bad_plan"
        if not np.isfinite(alts).all():
            return "non_finite"
        if np.abs(alts).max() > MAX_ABS_POSITION_M:
            return "out_of_range"
    return None


def _check_obstacle(obstacle: ObstacleEstimate) -> str | None:
    """An obstacle a plan was made for: finite, within the swarm's space, a radius and a
    margin no larger than the sensor's reach, a speed no faster than anything we track."""
    if not _finite(*obstacle.ne_m, *obstacle.vel_ne_m_s, obstacle.radius_m,
                   obstacle.uncertainty_margin_m):  # fmt: skip
        return "non_finite"
    if max(map(abs, obstacle.ne_m)) > MAX_ABS_POSITION_M:
        return "out_of_range"
    if math.hypot(*obstacle.vel_ne_m_s) > MAX_SPEED_M_S:
        return "out_of_range"
    if not 0.0 <= obstacle.radius_m <= MAX_RANGE_M:
        return "out_of_range"
    if not 0.0 <= obstacle.uncertainty_margin_m <= MAX_RANGE_M:
        return "out_of_range"
    return _check_band(obstacle.altitude_band_m)
