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
