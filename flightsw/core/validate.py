"""Checks every received message must pass before it reaches the decision code.

A message that fails is dropped and counted by reason; nothing here raises. Decoding errors
(bytes that are not a message at all) are the transport's to count; these are the checks of
content: finite numbers, plausible ranges, and a sender that belongs to the swarm.
"""

from __future__ import annotations

import math

from flightsw.core.messages import WIRE_VERSION, DetectionMsg, StateMsg

MAX_RANGE_M = 10_000.0
MAX_ABS_POSITION_M = 1.0e6
MAX_SPEED_M_S = 200.0


def _finite(*values: float) -> bool:
    # One sum instead of a test per value: NaN and inf propagate through it, and a sum
    # that overflows comes from values far outside any plausible range anyway.
    return math.isfinite(sum(values))


def check_message(msg: object, swarm_size: int, own_id: int) -> str | None:
    """``None`` when ``msg`` may be used, else the reason to drop it."""
    if not isinstance(msg, StateMsg | DetectionMsg):
        return "unknown_type"
    if msg.v != WIRE_VERSION:
        return "version"
    if not 1 <= msg.sender_id <= swarm_size:
        return "unknown_sender"
    if msg.sender_id == own_id:
        return "impersonation"
    if not math.isfinite(msg.t_s):
        return "non_finite"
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
        return None
    (on, oe), (vn, ve) = msg.observer_ne_m, msg.observer_vel_ne_m_s
    if not _finite(on, oe, vn, ve, msg.range_m, msg.bearing_rad, msg.left_edge_rad,
                   msg.right_edge_rad):  # fmt: skip
        return "non_finite"
    if not 0.0 < msg.range_m <= MAX_RANGE_M:
        return "bad_range"
    if max(abs(on), abs(oe)) > MAX_ABS_POSITION_M or math.hypot(vn, ve) > MAX_SPEED_M_S:
        return "out_of_range"
    return None
