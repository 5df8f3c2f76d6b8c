"""ORCA baseline: reciprocal swaps, a non-cooperative obstacle, determinism, the setpoint."""

import math

import numpy as np
import pytest

from flightsw.core.messages import StateMsg
from flightsw.core.orca import (
    OrcaNeighbour,
    OrcaParams,
    orca_neighbours,
    orca_target,
    orca_velocity,
)

PARAMS = OrcaParams()
RADIUS_M = 1.25
DT_S = PARAMS.time_step_s


def toward(pos, goal, speed):
    d = (goal[0] - pos[0], goal[1] - pos[1])
    n = math.hypot(*d)
    k = min(speed, n) / n if n > 1e-9 else 0.0
    return (d[0] * k, d[1] * k)


def accel_limited(v_now, v_cmd, accel_m_s2, dt_s):
    """The velocity after one tick of a vehicle that can change its velocity by at most
    ``accel_m_s2`` (a crude multicopter)."""
    dv = (v_cmd[0] - v_now[0], v_cmd[1] - v_now[1])
    n = math.hypot(*dv)
    k = min(1.0, accel_m_s2 * dt_s / n) if n > 0 else 0.0
    return (v_now[0] + dv[0] * k, v_now[1] + dv[1] * k)


def time_to_contact_s(rel_pos, rel_vel, radius_m):
    """When two discs moving at constant velocity first touch (inf: never); ``rel_pos``,
    ``rel_vel``: the other's position and velocity relative to this one."""
    px, py = rel_pos
    vx, vy = rel_vel
    a = vx * vx + vy * vy
    b = px * vx + py * vy
    c = px * px + py * py - radius_m**2
    disc = b * b - a * c
    if a < 1e-12 or disc < 0.0 or b >= 0.0:
        return math.inf
    return (-b - math.sqrt(disc)) / a


def test_head_on_swap_keeps_two_radii_apart():
    a, b = (0.1, -10.0), (0.0, 10.0)
    goal_a, goal_b = (0.0, 10.0), (0.0, -10.0)
    va = vb = (0.0, 0.0)
    closest = math.inf
    for _ in range(int(30.0 / DT_S)):
        na = orca_velocity(
            a, va, toward(a, goal_a, 2.0), [OrcaNeighbour(b, vb, RADIUS_M, True)],
            RADIUS_M, 4.0, PARAMS,
        )  # fmt: skip
        nb = orca_velocity(
            b, vb, toward(b, goal_b, 2.0), [OrcaNeighbour(a, va, RADIUS_M, True)],
            RADIUS_M, 4.0, PARAMS,
        )  # fmt: skip
        va, vb = na, nb
        a = (a[0] + va[0] * DT_S, a[1] + va[1] * DT_S)
        b = (b[0] + vb[0] * DT_S, b[1] + vb[1] * DT_S)
        closest = min(closest, math.dist(a, b))
    assert closest >= 2.0 * RADIUS_M - 1e-4
    assert math.dist(a, goal_a) < 0.1 and math.dist(b, goal_b) < 0.1, "both got through"


@pytest.mark.parametrize("cooperative", [False, True])
def test_one_call_takes_full_responsibility_for_an_obstacle(cooperative):
    """Straight at an obstacle coming the other way: the velocity ORCA returns, held by the
    vehicle while the obstacle holds its own, keeps clear for the whole horizon. Treated as
    a peer (half the avoidance), the obstacle would not be avoided."""
    own_vel = (0.0, 2.0)
    obstacle = OrcaNeighbour((0.3, 14.0), (0.0, -1.0), 3.0 + RADIUS_M, cooperative)
    v = orca_velocity((0.0, 0.0), own_vel, own_vel, [obstacle], RADIUS_M, 4.0, PARAMS)
    rel_vel = (obstacle.vel_ne_m_s[0] - v[0], obstacle.vel_ne_m_s[1] - v[1])
    ttc = time_to_contact_s(obstacle.pos_ne_m, rel_vel, obstacle.radius_m + RADIUS_M * 0.999)
    if cooperative:
        assert ttc < PARAMS.time_horizon_s
    else:
        assert ttc >= PARAMS.time_horizon_s


def test_straight_at_a_moving_obstacle_keeps_out_of_it():
    """A vehicle that can accelerate at 2 m/s² cruises at 2 m/s straight at an obstacle of
    radius 3 m coming at 1.5 m/s; it sees the obstacle at 25 m and steers around it."""
    pos, vel = (0.0, 0.0), (0.0, 2.0)
    obs, obs_vel, obs_r = (0.2, 25.0), (0.0, -1.5), 3.0
    goal = (0.0, 60.0)
    clearance = math.inf
    for _ in range(int(25.0 / DT_S)):
        nb = OrcaNeighbour(obs, obs_vel, obs_r + RADIUS_M, False)
        cmd = orca_velocity(pos, vel, toward(pos, goal, 2.0), [nb], RADIUS_M, 4.0, PARAMS)
        vel = accel_limited(vel, cmd, 2.0, DT_S)
        pos = (pos[0] + vel[0] * DT_S, pos[1] + vel[1] * DT_S)
        obs = (obs[0] + obs_vel[0] * DT_S, obs[1] + obs_vel[1] * DT_S)
        clearance = min(clearance, math.dist(pos, obs) - obs_r)
    assert clearance >= 2.0 * RADIUS_M - 0.25, "kept the separation from the edge"
    assert pos[1] > 40.0, "and went on past it"


def test_deterministic_and_stateless():
    nbs = [
        OrcaNeighbour((5.0 * math.cos(i), 5.0 * math.sin(i) + 3.0), (0.5, 1.0), RADIUS_M, i > 0)
        for i in range(8)
    ]
    args = ((0.0, 0.0), (0.0, 2.0), (0.0, 2.0), nbs, RADIUS_M, 4.0, PARAMS)
    first = orca_velocity(*args)
    orca_velocity((1.0, 1.0), (3.0, 0.0), (-2.0, 0.0), nbs[:3], RADIUS_M, 4.0, PARAMS)
    assert orca_velocity(*args) == first
    assert first != (0.0, 2.0), "the neighbours changed the velocity"


def test_alone_flies_the_preferred_velocity_capped():
    assert orca_velocity((0.0, 0.0), (0.0, 0.0), (3.0, 4.0), [], RADIUS_M, 2.5, PARAMS) == (
        pytest.approx(1.5),
        pytest.approx(2.0),
    )


def peer(pid, t_s, pos, vel):
    return StateMsg(
        sender_id=pid, t_s=t_s, pos_ned_m=(*pos, -10.0), vel_ned_m_s=(*vel, 0.0),
        phase="cruise", slot=pid - 1, ready=True,
    )  # fmt: skip


def test_neighbours_predict_peers_and_leave_far_ones_out():
    peers = [peer(2, 9.5, (0.0, 4.0), (2.0, 0.0)), peer(3, 10.0, (100.0, 0.0), (0.0, 0.0))]
    out = orca_neighbours((0.0, 0.0), peers, [], 10.0, RADIUS_M, 50.0)
    assert len(out) == 1
    assert out[0].pos_ne_m == pytest.approx((1.0, 4.0))
    assert out[0].cooperative and out[0].radius_m == RADIUS_M


def test_setpoint_leads_the_vehicle_by_one_period_of_the_orca_velocity():
    own = (10.0, 20.0, -10.0)
    pos, vel = orca_target(
        own_ne_m=own,
        own_vel_ne_m_s=(0.0, 2.0, 0.0),
        target_ne_m=np.array([10.0, 22.0]),
        target_vel_ne_m_s=np.array([0.0, 2.0]),
        peers=[],
        tracks=[],
        t_s=0.0,
        min_separation_m=2.0,
        max_speed_m_s=4.0,
        params=PARAMS,
    )
    # Preferred: feed-forward 2 m/s plus the gain times 2 m of error, capped at 4 m/s.
    assert vel == pytest.approx([0.0, 2.0 + PARAMS.position_gain * 2.0])
    assert pos == pytest.approx([10.0, 20.0 + vel[1] * PARAMS.time_step_s])


@pytest.mark.parametrize("cooperative", [False, True])
def test_a_neighbour_on_top_of_the_vehicle_gives_a_finite_velocity(cooperative):
    nb = OrcaNeighbour((0.0, 0.0), (1.0, 0.0), RADIUS_M, cooperative)
    v = orca_velocity((0.0, 0.0), (1.0, 0.0), (1.0, 0.0), [nb], RADIUS_M, 4.0, PARAMS)
    assert all(math.isfinite(x) for x in v) and math.hypot(*v) <= 4.0 + 1e-6
