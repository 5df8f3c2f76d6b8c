"""The reactive baseline: ORCA (optimal reciprocal collision avoidance) toward fixed slots.

Each tick a vehicle asks RVO2 (the reference ORCA implementation, through ``pyrvo``) for the
velocity nearest its preferred one — toward its own, never reassigned, slot on the moving
route reference, with the reference velocity as feed-forward — that keeps clear of its live
peers and of the confirmed obstacle tracks for ``time_horizon_s``. No plan is made and no
slot changes hands: this is the "reactive baseline with fixed slots" the planned method is
compared with.

Purity: a small RVO simulator is built for every call, holding only this vehicle (agent 0)
and its neighbours in coordinates relative to the vehicle (float32 inside RVO2 stays exact
to a few micrometres there), stepped once, read, and dropped. Nothing survives the call, so
the same inputs give the same velocity. Only agent 0 looks for neighbours; the others are
given no neighbours, so they do not react and cost nothing.

Reciprocity. RVO2 lets each agent of a pair take half of the avoidance: agent A's ORCA
half-plane passes through ``v_A + u/2``, where ``u`` is the smallest change of the relative
velocity that leaves the velocity obstacle. That is right for a peer, which runs the same
rule and takes the other half; an obstacle does not cooperate, so for it the vehicle must
take all of ``u`` (the half-plane through ``v_A + u``). RVO2 has no per-neighbour switch
for that, but the velocity obstacle scales: with relative position ``p``, combined radius
``r`` and relative velocity ``w``, presenting ``2p``, ``2r`` and ``2w`` gives exactly
``2u`` (the truncated cone obeys ``VO(2p, 2r, τ) = 2·VO(p, r, τ)``; the overlap branch,
which divides ``p`` by the time step, scales the same way). So an obstacle enters as an
agent at twice its relative position, with radius ``r_A + 2·r_B`` (so that the combined
radius doubles) and velocity ``2·v_B − v_A`` (so that the relative velocity doubles):
RVO2's half of ``2u`` is then the full ``u``, for the same horizon, with RVO2 unchanged.
The obstacle's own reaction is never computed (it has no neighbours), and its preferred
velocity is its tracked velocity.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
import pyrvo

from flightsw.core.messages import StateMsg
from flightsw.core.safety import commanded_velocity, limit_speed
from flightsw.core.tracking import Track


@dataclass(frozen=True)
class OrcaParams:
    time_horizon_s: float = 5.0
    """How far ahead a conflict with a peer or an obstacle is avoided."""
    margin_m: float = 0.25
    """Added to half the minimum separation for the vehicle's ORCA radius (and to an
    obstacle's radius): a pair of vehicles keeps ``min_separation_m + 2·margin_m``."""
    time_step_s: float = 0.05
    """The control period (20 Hz). RVO2's time step: inside a neighbour's radius, the
    velocity that leaves the overlap within one period (a longer one lets a grazing contact
    sink in); and the lead of the position setpoint over the vehicle."""
    position_gain: float = 0.95
    """The autopilot's position gain (PX4 MPC_XY_P): the preferred velocity is what the slot
    setpoint would ask of it."""


@dataclass(frozen=True)
class OrcaNeighbour:
    """A peer or an obstacle as ORCA sees it: position ``(2,)`` north-east m, velocity
    ``(2,)`` m/s, radius m (its own, not the combined one)."""

    pos_ne_m: tuple[float, float]
    vel_ne_m_s: tuple[float, float]
    radius_m: float
    cooperative: bool
    """A peer that runs ORCA too (takes half of each avoidance); False for an obstacle."""


def orca_velocity(
    own_ne_m: tuple[float, float],
    own_vel_ne_m_s: tuple[float, float],
    preferred_ne_m_s: tuple[float, float],
    neighbours: Iterable[OrcaNeighbour],
    radius_m: float,
    max_speed_m_s: float,
    params: OrcaParams,
) -> tuple[float, float]:
    """The ORCA velocity ``(2,)`` m/s north-east: nearest ``preferred`` (speed-limited)
    that is collision-free for ``params.time_horizon_s`` against every neighbour (RVO2's
    linear programs; when infeasible, the velocity that violates the half-planes least)."""
    on, oe = own_ne_m
    vn, ve = own_vel_ne_m_s
    agents = []
    for nb in neighbours:
        rn, re = nb.pos_ne_m[0] - on, nb.pos_ne_m[1] - oe
        if nb.cooperative:
            agents.append(((rn, re), nb.vel_ne_m_s, nb.radius_m, nb.vel_ne_m_s))
        else:  # see the module docstring: everything relative doubles, so ORCA's half is all
            vel = (2.0 * nb.vel_ne_m_s[0] - vn, 2.0 * nb.vel_ne_m_s[1] - ve)
            agents.append(((2.0 * rn, 2.0 * re), vel, radius_m + 2.0 * nb.radius_m, vel))
    if not agents:
        return limit_speed(preferred_ne_m_s[0], preferred_ne_m_s[1], max_speed_m_s)
    reach = max(math.hypot(*a[0]) + a[2] for a in agents) + radius_m + 1.0
    sim = pyrvo.RVOSimulator()
    sim.set_time_step(params.time_step_s)
    horizon = params.time_horizon_s
    sim.add_agent(
        (0.0, 0.0), reach, len(agents), horizon, horizon, radius_m, max_speed_m_s, (vn, ve)
    )
    sim.set_agent_pref_velocity(0, preferred_ne_m_s)
    for pos, vel, radius, preferred in agents:
        # No neighbours: this agent's own new velocity is never computed against anyone.
        k = sim.add_agent(pos, 0.0, 0, horizon, horizon, radius, 1e3, vel)
        sim.set_agent_pref_velocity(k, preferred)
    sim.do_step()
    v = sim.get_agent_velocity(0)
    vn, ve = float(v.x), float(v.y)
    if not (math.isfinite(vn) and math.isfinite(ve)):
        # RVO2 divides by |w|, which is zero when a neighbour sits exactly on the vehicle
        # with the same velocity: no direction is better, and the safety filter follows.
        return limit_speed(preferred_ne_m_s[0], preferred_ne_m_s[1], max_speed_m_s)
    return vn, ve


def orca_neighbours(
    own_ne_m: tuple[float, float],
    peers: Iterable[StateMsg],
    tracks: Iterable[Track],
    t_s: float,
    radius_m: float,
    reach_m: float,
) -> list[OrcaNeighbour]:
    """Live peers (their last state predicted to ``t_s`` at constant velocity) closer than
    ``reach_m`` on each axis, and every confirmed track (already predicted to ``t_s``),
    its radius grown by ``min_separation/2 + margin`` so that the vehicle keeps the whole
    minimum separation from the obstacle's edge."""
    on, oe = own_ne_m
    out = []
    for m in peers:
        dt = t_s - m.t_s
        (pn, pe, _), (vn, ve, _) = m.pos_ned_m, m.vel_ned_m_s
        pn, pe = pn + vn * dt, pe + ve * dt
        if abs(pn - on) < reach_m and abs(pe - oe) < reach_m:
            out.append(OrcaNeighbour((pn, pe), (vn, ve), radius_m, cooperative=True))
    for track in tracks:
        x = track.x.tolist()
        out.append(OrcaNeighbour((x[0], x[1]), (x[2], x[3]), track.radius_m + radius_m, False))
    return out


def orca_target(
    *,
    own_ne_m: tuple[float, ...],
    own_vel_ne_m_s: tuple[float, ...],
    target_ne_m: np.ndarray,
    target_vel_ne_m_s: np.ndarray,
    peers: Iterable[StateMsg],
    tracks: Iterable[Track],
    t_s: float,
    min_separation_m: float,
    max_speed_m_s: float,
    params: OrcaParams,
) -> tuple[np.ndarray, np.ndarray]:
    """The setpoint ``(pos (2,), vel (2,))`` north-east that flies the ORCA velocity: the
    preferred velocity is what the slot setpoint ``target`` (with feed-forward
    ``target_vel``) asks of the autopilot, capped at ``max_speed_m_s``; the setpoint is the
    vehicle's position led by ``time_step_s`` of the ORCA velocity, with that velocity
    as feed-forward. ``tracks``: the confirmed tracks predicted to ``t_s``."""
    own = (own_ne_m[0], own_ne_m[1])
    radius = 0.5 * min_separation_m + params.margin_m
    desired = commanded_velocity(
        own,
        (float(target_ne_m[0]), float(target_ne_m[1])),
        (float(target_vel_ne_m_s[0]), float(target_vel_ne_m_s[1])),
        params.position_gain,
    )
    preferred = limit_speed(*desired, max_speed_m_s)
    # A peer farther than this cannot enter the horizon even closing at twice the top speed.
    reach = 2.0 * radius + 2.0 * max_speed_m_s * params.time_horizon_s
    neighbours = orca_neighbours(own, peers, tracks, t_s, radius, reach)
    vn, ve = orca_velocity(
        own,
        (own_vel_ne_m_s[0], own_vel_ne_m_s[1]),
        preferred,
        neighbours,
        radius,
        max_speed_m_s,
        params,
    )
    lead = params.time_step_s
    return np.array([own[0] + vn * lead, own[1] + ve * lead]), np.array([vn, ve])
