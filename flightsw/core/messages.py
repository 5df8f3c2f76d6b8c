"""Messages vehicles exchange: typed, versioned structs (msgspec).

The same structs travel over the in-memory bus of the fast simulator and, encoded, over Zenoh.
Positions are in the swarm frame (local NED at the mission origin), metres and m/s.
"""

from __future__ import annotations

import msgspec

WIRE_VERSION = 1


class StateMsg(msgspec.Struct, frozen=True, kw_only=True, tag="state"):
    """A vehicle's state as its peers need it."""

    v: int = WIRE_VERSION
    sender_id: int
    t_s: float
    pos_ned_m: tuple[float, float, float]
    vel_ned_m_s: tuple[float, float, float]
    phase: str
    slot: int
    ready: bool
    go_time_s: float | None = None


class DetectionMsg(msgspec.Struct, frozen=True, kw_only=True, tag="detection"):
    """One sensor return about one obstacle (the paper's D, θ_LOL, θ_LOR), swarm frame.

    Bearings are radians clockwise from north, as seen from the observer; the left edge has
    the smaller bearing. ``observer_*`` is where the observing vehicle was and how it moved.
    """

    v: int = WIRE_VERSION
    sender_id: int
    seq: int
    t_s: float
    observer_ne_m: tuple[float, float]
    observer_vel_ne_m_s: tuple[float, float]
    range_m: float
    bearing_rad: float
    left_edge_rad: float
    right_edge_rad: float
    altitude_band_m: tuple[float, float] | None = None
    """The altitudes (m up in the swarm frame) the obstacle spans, bottom and top, when the
    sensor measures them (from its returns' elevations); None: not measured, taken as every
    altitude. Senders that predate it omit it."""


class ObstacleEstimate(msgspec.Struct, frozen=True, kw_only=True):
    """An obstacle as a plan was made for it: its estimate at the plan's start, its radius
    and the margin its track's uncertainty was given (swarm frame)."""

    ne_m: tuple[float, float]
    vel_ne_m_s: tuple[float, float]
    radius_m: float
    uncertainty_margin_m: float = 0.0
    altitude_band_m: tuple[float, float] | None = None
    """The altitudes (m up in the swarm frame) the obstacle spans, bottom and top; None:
    every altitude. Only a 3-D plan uses it."""


class PlanMsg(msgspec.Struct, frozen=True, kw_only=True, tag="plan"):
    """An avoidance plan proposed for the whole swarm: timed waypoints per vehicle.

    Waypoint j of every vehicle is where it should be at ``t0_s + j * step_s`` (swarm frame,
    north-east metres); the last is the highest formation disturbance. Plans of a higher
    ``epoch`` replace lower ones; within an epoch the lowest ``score``, then the lowest
    ``proposer_id``, wins. Vehicles repeat the plan they adopted: ``sender_id`` is who sent
    this copy, ``proposer_id`` who made the plan.
    """

    v: int = WIRE_VERSION
    sender_id: int
    proposer_id: int
    epoch: int
    score: float
    t0_s: float
    step_s: float
    vehicle_ids: tuple[int, ...]
    waypoints_ne_m: tuple[tuple[tuple[float, float], ...], ...]
    obstacle_ne_m: tuple[float, float]
    """The obstacle estimate the plan was made for, at ``t0_s``."""
    obstacle_vel_ne_m_s: tuple[float, float]
    obstacle_radius_m: float
    generations: int = 0
    more_obstacles: tuple[ObstacleEstimate, ...] = ()
    """Further obstacles the plan keeps clear of, when several threaten at once (the most
    urgent is ``obstacle_*``). Senders that predate it omit it: none."""
    altitudes_m: tuple[tuple[float, ...], ...] = ()
    """A 3-D plan's altitude (m up in the swarm frame) at each waypoint, per vehicle; empty:
    a level plan, flown at the mission's altitude."""
    obstacle_altitude_band_m: tuple[float, float] | None = None
    """The altitudes the most urgent obstacle spans (see :class:`ObstacleEstimate`)."""


def plan_obstacles(plan: PlanMsg) -> list[ObstacleEstimate]:
    """Every obstacle a plan was made for, the most urgent first."""
    first = ObstacleEstimate(
        ne_m=plan.obstacle_ne_m,
        vel_ne_m_s=plan.obstacle_vel_ne_m_s,
        radius_m=plan.obstacle_radius_m,
        altitude_band_m=plan.obstacle_altitude_band_m,
    )
    return [first, *plan.more_obstacles]


def state_ne_at(msg: StateMsg, t_s: float) -> tuple[float, float]:
    """A peer's reported horizontal position carried forward at its reported velocity to
    ``t_s``."""
    dt = t_s - msg.t_s
    return (msg.pos_ned_m[0] + msg.vel_ned_m_s[0] * dt, msg.pos_ned_m[1] + msg.vel_ned_m_s[1] * dt)
