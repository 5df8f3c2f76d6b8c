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
