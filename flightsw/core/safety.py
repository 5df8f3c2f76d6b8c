"""The last safety filter every setpoint passes, whatever the planner said.

A control-barrier-function filter on the horizontal velocity. For each neighbour j (a peer,
or a tracked obstacle) let ``h_j = |p_j − p| − R_j`` be the spare distance, with ``R_j`` the
required separation (``min_separation_m`` + a margin for a peer; obstacle radius +
``min_separation_m`` + margin for an obstacle) and ``n_j`` the unit vector towards it. The
filter keeps

    d h_j / dt = −n_j · (v − v_j) ≥ −h_j / T

i.e. the gap may close no faster than it takes ``T`` seconds to use the spare distance up: it
shrinks at most exponentially towards ``R_j`` and never crosses it while the neighbours hold
their velocities. That alone assumes the vehicle takes the new velocity at once; a
multicopter brakes at a bounded rate, so the closing speed is also held to what it can still
shed within the spare distance, ``sqrt(2 a_b h_j)`` with ``a_b`` a fraction of the maximum
acceleration (the rest is room for the autopilot's lag):

    −n_j · (v − v_j) ≥ −min(h_j / T, sqrt(2 a_b h_j))

(the first term binds near the limit, the second when a fast neighbour is still far).
Each constraint is a half-plane on the vehicle's velocity ``v``; the filter returns the
velocity nearest to the one the setpoint asks for inside all of them (alternating
projections, then the speed limit). Slowing down and side-stepping both come out of that
projection. When it intervenes, the setpoint becomes a pure velocity command
(position = where the vehicle is, feed-forward = the safe velocity), which a PX4 position
controller flies exactly.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import msgspec

from flightsw.core.membership import stopping_point_ne_m
from flightsw.core.messages import StateMsg, state_ne_at
from flightsw.core.tracking import Track, max_std_m


@dataclass(frozen=True)
class SafetyParams:
    margin_m: float = 0.5
    """Added to every required separation: room for tracking and estimation error (in
    flight, 3 σ of two vehicles' stated position errors differenced, if more: 1.27 m at
    0.3 m each; at 2 σ, vehicles of a plan flown at the top speed in gusts came within
    1.8 m of each other, one lagging its plan and the one behind on it)."""
    track_k_sigma: float = 2.0
    """Standard deviations of a track's position (predicted to now) added to the distance
    kept from its obstacle: one that no sensor looks at is carried by its prediction, whose
    uncertainty grows."""
    track_margin_cap_m: float = 1.0
    """At most this much is added so: after seconds unseen the prediction's deviation has
    grown to metres, and vehicles kept that far from it could not re-form past it."""
    time_constant_s: float = 1.0
    """T: how fast a gap may close towards its limit."""
    velocity_response_s: float = 1.0 / 1.8
    """How long the autopilot takes to bring the vehicle's velocity to a new command (the
    velocity loop's time constant, 1 / MPC_XY_VEL_P_ACC at PX4's default 1.8 in
    ``src/modules/mc_pos_control/multicopter_position_control_params.c``): a vehicle
    flying faster towards a neighbour than its barrier allows covers about this many
    seconds of the excess before it obeys, so the filter asks that much less."""
    braking_fraction: float = 0.5
    """a_b / maximum acceleration: the braking the closing-speed bound counts on."""
    position_gain: float = 0.95
    """The autopilot's position gain (PX4 MPC_XY_P), to know the velocity a setpoint asks."""
    iterations: int = 8
    tolerance_m_s: float = 0.05
    """A change of the commanded velocity smaller than this is not an intervention."""


class Neighbour(msgspec.Struct, frozen=True):
    """A neighbour as the barrier sees it (a struct: every vehicle builds several a tick)."""

    pos_ne_m: tuple[float, float]
    vel_ne_m_s: tuple[float, float]
    required_m: float
    """Centre-to-centre distance to keep."""
    reciprocal: bool = False
    """A peer, which keeps the same barrier towards this vehicle (an obstacle does not)."""


def neighbours_of(
    *,
    own_ne: tuple[float, float],
    t_s: float,
    live: Iterable[StateMsg],
    silent: Iterable[StateMsg],
    tracks: Iterable[Track],
    min_separation_m: float,
    max_speed_m_s: float,
    accel_m_s2: float,
    params: SafetyParams,
) -> list[Neighbour]:
    """What one vehicle's barrier keeps clear of at ``t_s``: the live peers (predicted to
    then; reciprocal), the confirmed tracks (a remembered one with some of its growing
    uncertainty, ``track_k_sigma``) and the peers gone silent, where their autopilots stop
    them (the offboard-loss failsafe). A peer farther than it could close within the
    barrier's time constant at twice the top speed cannot make its barrier active and is
    left out (large swarms have many)."""
    keep_peer = min_separation_m + params.margin_m
    reach = keep_peer + 2.0 * max_speed_m_s * params.time_constant_s
    on, oe = own_ne
    out = []
    for m in live:
        pn, pe = state_ne_at(m, t_s)
        vn, ve = m.vel_ned_m_s[0], m.vel_ned_m_s[1]
        if abs(pn - on) < reach and abs(pe - oe) < reach:
            out.append(Neighbour((pn, pe), (vn, ve), keep_peer, reciprocal=True))
    for track in tracks:
        x = track.x.tolist()
        spread = min(params.track_k_sigma * max_std_m(track.P[:2, :2]), params.track_margin_cap_m)
        keep = track.radius_m + keep_peer + spread
        out.append(Neighbour((x[0], x[1]), (x[2], x[3]), keep))
    for m in silent:
        (pn, pe, _), (vn, ve, _) = m.pos_ned_m, m.vel_ned_m_s
        stop = stopping_point_ne_m((pn, pe), (vn, ve), accel_m_s2)
        if abs(stop[0] - on) < reach and abs(stop[1] - oe) < reach:
            out.append(Neighbour(stop, (0.0, 0.0), keep_peer))
    return out


def commanded_velocity(
    pos_ne_m: tuple[float, float],
    sp_pos_ne_m: tuple[float, float],
    sp_vel_ne_m_s: tuple[float, float],
    gain: float,
) -> tuple[float, float]:
    """The horizontal velocity a position setpoint with feed-forward asks the autopilot for."""
    return (
        sp_vel_ne_m_s[0] + gain * (sp_pos_ne_m[0] - pos_ne_m[0]),
        sp_vel_ne_m_s[1] + gain * (sp_pos_ne_m[1] - pos_ne_m[1]),
    )


def limit_speed(vn: float, ve: float, max_speed_m_s: float) -> tuple[float, float]:
    """The velocity scaled down to ``max_speed_m_s`` if it is faster."""
    speed = math.hypot(vn, ve)
    if speed > max_speed_m_s:
        k = max_speed_m_s / speed
        return vn * k, ve * k
    return vn, ve


def safe_velocity(
    pos_ne_m: tuple[float, float],
    desired_ne_m_s: tuple[float, float],
    *,
    neighbours: list[Neighbour],
    max_speed_m_s: float,
    params: SafetyParams,
    max_accel_m_s2: float = math.inf,
    own_vel_ne_m_s: tuple[float, float] | None = None,
) -> tuple[tuple[float, float], int]:
    """The velocity nearest ``desired`` that keeps every barrier; and how many barriers
    were active (0: the desired velocity, speed-limited, was already safe).

    ``own_vel_ne_m_s``: the vehicle's velocity now. The barrier is on the velocity the
    vehicle flies, not the one it is told: where it closes on a neighbour faster than
    the bound (still braking from a manoeuvre, or pushed by a gust), the bound is lowered
    by the distance that excess covers while the autopilot responds
    (:attr:`SafetyParams.velocity_response_s`), spread over ``T``.

    Plain floats on purpose: a handful of 2-vectors per tick on every vehicle, where NumPy's
    per-call overhead would be most of the cost."""
    vn, ve = limit_speed(desired_ne_m_s[0], desired_ne_m_s[1], max_speed_m_s)
    braking = params.braking_fraction * max_accel_m_s2
    planes = []
    outrun: list[tuple[float, Neighbour]] = []
    active = 0
    for nb in neighbours:
        dn, de = nb.pos_ne_m[0] - pos_ne_m[0], nb.pos_ne_m[1] - pos_ne_m[1]
        dist = math.hypot(dn, de)
        if dist < 1e-6:
            continue
        nn, ne = dn / dist, de / dist
        # n·v <= n·v_j + min(h/T, sqrt(2 a_b h)), with h the spare distance
        spare = dist - nb.required_m
        closing = spare / params.time_constant_s
        if spare > 0.0:
            closing = min(closing, math.sqrt(2.0 * braking * spare))
        approach = nn * nb.vel_ne_m_s[0] + ne * nb.vel_ne_m_s[1]
        bound = approach + closing
        if own_vel_ne_m_s is not None:
            excess = nn * own_vel_ne_m_s[0] + ne * own_vel_ne_m_s[1] - bound
            if excess > 0.0:
                bound -= excess * params.velocity_response_s / params.time_constant_s
        binding = nn * vn + ne * ve > bound + 1e-9
        active += binding
        # An obstacle that closes in faster than the vehicle can back away soon has a
        # barrier no velocity within the top speed keeps, and slowing down or retreating
        # only lets it overrun the vehicle later: once its barrier binds, the vehicle goes
        # across its course instead. (A peer a gust pushed above the top speed keeps its
        # own barrier towards this vehicle.)
        if binding and not nb.reciprocal and approach < -max_speed_m_s:
            outrun.append((bound, nb))
        else:
            planes.append((nn, ne, bound))
    if not active:
        return (vn, ve), 0
    if outrun:
        worst = min(outrun, key=lambda b: b[0])[1]
        vn, ve = _escape_velocity(worst, pos_ne_m, (vn, ve), max_speed_m_s)
    for _ in range(params.iterations):
        moved = False
        for nn, ne, bound in planes:
            excess = nn * vn + ne * ve - bound
            if excess > 1e-9:
                vn, ve = vn - excess * nn, ve - excess * ne
                moved = True
        if not moved:
            break
    return limit_speed(vn, ve, max_speed_m_s), active


def _escape_velocity(
    neighbour: Neighbour,
    pos_ne_m: tuple[float, float],
    desired_ne_m_s: tuple[float, float],
    max_speed_m_s: float,
) -> tuple[float, float]:
    """Full speed across the course of a neighbour that closes in faster than the vehicle
    can back away.

    Backing away, which the projection would command, is the worst answer then: the
    neighbour overruns the vehicle at the difference of their speeds. Going across its
    course, to the side of it the vehicle already is (else the side the desired velocity
    leans to, else its right), gains the most miss distance in the time left."""
    vjn, vje = neighbour.vel_ne_m_s
    speed = math.hypot(vjn, vje)
    tn, te = -vje / speed, vjn / speed  # across its course, to its left
    rel_n, rel_e = pos_ne_m[0] - neighbour.pos_ne_m[0], pos_ne_m[1] - neighbour.pos_ne_m[1]
    side = tn * rel_n + te * rel_e
    if abs(side) < 1e-3:
        side = tn * desired_ne_m_s[0] + te * desired_ne_m_s[1]
    sign = 1.0 if side > 1e-9 else -1.0
    return sign * tn * max_speed_m_s, sign * te * max_speed_m_s
