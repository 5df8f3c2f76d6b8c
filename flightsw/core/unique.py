"""The dedicated-leader baseline (the paper's "Unique").

One vehicle leads for the whole mission (vehicle 1 on the apex slot); the slots never change.

- The leader flies the route. Its route clock ``τ = t − go − lag`` normally runs with time;
  while it avoids, the clock follows the leader's own progress along the route (it never
  gets ahead of the leader), and after the plan it waits abeam of the leader until the
  leader is back on its slot's line: the swarm waits for its leader to resume the front.
  It waits only where the formation can stand: with an obstacle that would reach the
  standing formation (one that follows the swarm) the clock runs on.
- A follower keeps its slot relative to the leader's actual position (the leader's
  :class:`~flightsw.core.messages.StateMsg`, predicted to now), not relative to the route.

All positions north-east in the swarm frame (m), velocities m/s.
"""

from __future__ import annotations

import numpy as np

from flightsw.core.messages import StateMsg
from flightsw.core.route import RouteProfile

LEADER_ID = 1
"""The dedicated leader (it holds slot 0, the apex, from the start)."""


def route_time_at_s(route: RouteProfile, distance_m: float) -> float:
    """The route time ``τ`` (s after departure) at which the reference has covered
    ``distance_m`` (clamped to the route). The profile's distance is monotone in ``τ``, so
    bisection finds it; 50 halvings resolve well below a microsecond."""
    if distance_m <= 0.0:
        return 0.0
    lo, hi = 0.0, route.duration_s
    if distance_m >= route.length_m:
        return hi
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        if route.distance_m(mid)[0] < distance_m:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def along_and_across_m(route: RouteProfile, point_ne_m: np.ndarray) -> tuple[float, float]:
    """A point's distance along the route from its start and its distance from the route
    line (unsigned)."""
    d = np.asarray(point_ne_m, dtype=float) - np.asarray(route.start_ne_m, dtype=float)
    u = route.direction_ne
    along = float(d @ u)
    across = abs(float(d[0] * u[1] - d[1] * u[0]))
    return along, across


def off_slot_line_m(
    route: RouteProfile, leader_ne_m: np.ndarray, apex_offset_ne_m: np.ndarray
) -> float:
    """How far the leader is from the line its slot travels: the route line shifted by the
    apex slot's offset from the centroid. In a V of an even number of drones the centroid is
    not on the apex's axis, so the route line itself is the wrong one to wait for."""
    implied_centroid = np.asarray(leader_ne_m, dtype=float) - np.asarray(apex_offset_ne_m)
    return along_and_across_m(route, implied_centroid)[1]


def leader_lag_s(
    *,
    lag_s: float,
    dt_s: float,
    t_s: float,
    go_time_s: float,
    route: RouteProfile,
    apex_forward_m: float,
    leader_ne_m: np.ndarray,
    avoiding: bool,
    displaced: bool,
) -> float:
    """The leader's new route-clock lag after a tick of ``dt_s``.

    ``apex_forward_m``: the apex slot's forward offset from the formation centroid (the
    reference is the centroid; the leader flies ``apex_forward_m`` ahead of it).
    ``avoiding``: a plan is being flown; ``displaced``: the leader is off its slot's line
    (:func:`off_slot_line_m`) by more than the tolerance after a plan. While avoiding, the
    clock may not run ahead of the leader's own progress. While displaced, it waits abeam
    of the leader: it goes no further than the leader's own progress (nor than time), and
    never back, so the leader flies straight back to its line instead of back along it,
    and the swarm, which keeps its slots about the leader, stands still with it."""
    if not (avoiding or displaced):
        return lag_s
    along, _ = along_and_across_m(route, leader_ne_m)
    tau_leader = route_time_at_s(route, along - apex_forward_m)
    if avoiding:
        return max(lag_s, t_s - go_time_s - tau_leader)
    tau_before = t_s - dt_s - go_time_s - lag_s
    return t_s - go_time_s - max(tau_before, min(tau_leader, t_s - go_time_s))


def follower_target(
    leader: StateMsg,
    t_s: float,
    own_offset_ne_m: np.ndarray,
    leader_offset_ne_m: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """A follower's slot relative to the leader's actual position: the leader's last state
    predicted to ``t_s`` plus the difference of the two slots' offsets (on the route's
    heading). Returns position ``(2,)`` and velocity feed-forward ``(2,)``."""
    dt = t_s - leader.t_s
    vel = np.array(leader.vel_ned_m_s[:2], dtype=float)
    pos = np.array(leader.pos_ned_m[:2], dtype=float) + vel * dt
    return pos + (own_offset_ne_m - leader_offset_ne_m), vel
