"""The last safety filter: its barrier bounds, and in closed loop with an acceleration-limited
vehicle (the way PX4 flies a velocity setpoint) it keeps the required distance."""

import math

import numpy as np
import pytest

from flightsw.core.safety import Neighbour, SafetyParams, safe_velocity

PARAMS = SafetyParams()
MAX_SPEED_M_S = 4.0
MAX_ACCEL_M_S2 = 2.0


def test_far_neighbours_leave_the_velocity_alone():
    v, active = safe_velocity(
        (0.0, 0.0),
        (0.0, 2.0),
        neighbours=[Neighbour((0.0, 60.0), (0.0, 0.0), 5.0)],
        max_speed_m_s=MAX_SPEED_M_S,
        params=PARAMS,
        max_accel_m_s2=MAX_ACCEL_M_S2,
    )
    assert active == 0 and v == (0.0, 2.0)


@pytest.mark.parametrize("spare_m", [0.5, 1.0, 2.0, 3.0])
def test_the_closing_speed_is_held_to_the_tighter_of_both_bounds(spare_m):
    required = 5.0
    nb = Neighbour((0.0, required + spare_m), (0.0, 0.0), required)
    v, active = safe_velocity(
        (0.0, 0.0),
        (0.0, 4.0),
        neighbours=[nb],
        max_speed_m_s=MAX_SPEED_M_S,
        params=PARAMS,
        max_accel_m_s2=MAX_ACCEL_M_S2,
    )
    a_b = PARAMS.braking_fraction * MAX_ACCEL_M_S2
    bound = min(spare_m / PARAMS.time_constant_s, math.sqrt(2.0 * a_b * spare_m))
    assert active == 1
    assert v[1] == pytest.approx(bound)
    assert v[0] == pytest.approx(0.0)


def fly(obstacle_vel_ne_m_s, desired_ne_m_s, max_accel_m_s2, seconds=20.0, dt=0.05,
        max_speed_m_s=MAX_SPEED_M_S, obstacle_ne_m=(0.0, 30.0)):  # fmt: skip
    """A vehicle that reaches the filter's velocity at ``MAX_ACCEL_M_S2`` at most, towards an
    obstacle 30 m ahead; the closest centre distance reached."""
    required = 3.0 + 2.5  # radius + separation + margin
    pos, vel = np.zeros(2), np.array(desired_ne_m_s, float)
    obs = np.array(obstacle_ne_m, float)
    obs_vel = np.array(obstacle_vel_ne_m_s, float)
    closest = math.inf
    for _ in range(int(seconds / dt)):
        nb = Neighbour(tuple(obs), tuple(obs_vel), required)
        cmd, _ = safe_velocity(
            tuple(pos),
            desired_ne_m_s,
            neighbours=[nb],
            max_speed_m_s=max_speed_m_s,
            params=PARAMS,
            max_accel_m_s2=max_accel_m_s2,
        )
        dv = np.array(cmd) - vel
        step = np.linalg.norm(dv)
        if step > MAX_ACCEL_M_S2 * dt:
            dv *= MAX_ACCEL_M_S2 * dt / step
        vel = vel + dv
        pos = pos + vel * dt
        obs = obs + obs_vel * dt
        closest = min(closest, float(np.linalg.norm(obs - pos)) - required)
    return closest


@pytest.mark.parametrize("obstacle_speed_m_s", [0.0, 1.0, 2.0, 2.7])
def test_an_acceleration_limited_vehicle_keeps_the_distance(obstacle_speed_m_s):
    """Flying at top speed into an obstacle that may come the other way: the braking bound
    makes the vehicle shed its speed in time (spare distance never below 0.05 m)."""
    args = ((0.0, -obstacle_speed_m_s), (0.0, MAX_SPEED_M_S))
    assert fly(*args, max_accel_m_s2=MAX_ACCEL_M_S2) >= -0.05


def test_without_the_braking_bound_an_oncoming_obstacle_gets_into_the_margin():
    """The same flight with unlimited braking assumed (the first-order barrier alone): the
    vehicle cannot follow the velocity it is given and overshoots by metres."""
    assert fly((0.0, -2.0), (0.0, MAX_SPEED_M_S), max_accel_m_s2=math.inf) < -2.0


def test_an_obstacle_faster_than_the_vehicle_is_escaped_across_its_course():
    """At top speed 2 m/s, an obstacle 3 m/s head-on and 0.5 m off the vehicle's line: no
    retreat outruns it, so once its barrier binds the filter goes across its course, to the
    side the vehicle is on, at top speed."""
    nb = Neighbour((0.5, 12.0), (0.0, -3.0), 5.5)
    (vn, ve), active = safe_velocity(
        (0.0, 0.0),
        (0.0, 2.0),
        neighbours=[nb],
        max_speed_m_s=2.0,
        params=PARAMS,
        max_accel_m_s2=MAX_ACCEL_M_S2,
    )
    assert active == 1
    assert vn == pytest.approx(-2.0) and ve == pytest.approx(0.0, abs=1e-9)
    # In closed loop, seen from 20 m, dead ahead or 0.5 m off: the vehicle keeps the whole
    # required distance (slowing down and backing away, it ended a metre inside it).
    for north_m in (0.0, 0.5):
        escaped = fly((0.0, -3.0), (0.0, 2.0), MAX_ACCEL_M_S2, max_speed_m_s=2.0,
                      obstacle_ne_m=(north_m, 20.0))  # fmt: skip
        assert escaped >= 0.0


def test_a_peer_faster_than_the_vehicle_is_not_escaped_across():
    """A peer a gust pushed above the top speed keeps its own barrier towards this vehicle:
    the projection holds the closing speed, with no dash across the peer's course (which
    flew vehicles of a swarm into their other neighbours)."""
    peer = Neighbour((0.5, 12.0), (0.0, -3.0), 5.5, reciprocal=True)
    (vn, ve), active = safe_velocity(
        (0.0, 0.0),
        (0.0, 2.0),
        neighbours=[peer],
        max_speed_m_s=2.0,
        params=PARAMS,
        max_accel_m_s2=MAX_ACCEL_M_S2,
    )
    assert active == 1
    assert abs(vn) < 0.5 and ve < 2.0


def _follow(own_velocity_known: bool, gust_m_s2: float, seconds: float = 15.0) -> float:
    """A vehicle told 2 m/s along the route behind a peer 6 m ahead at 1.5 m/s, its velocity
    loop a P controller (MPC_XY_VEL_P_ACC 1.8, acceleration 2 m/s²) under a steady push
    ``gust_m_s2`` forward; the least spare distance to 3.27 m reached."""
    dt, required = 0.05, 3.27
    pos, vel = np.zeros(2), np.array([0.0, 2.0])
    peer, peer_vel = np.array([0.0, 6.0]), np.array([0.0, 1.5])
    least = math.inf
    for _ in range(int(seconds / dt)):
        nb = Neighbour(tuple(peer), tuple(peer_vel), required, reciprocal=True)
        own = (float(vel[0]), float(vel[1])) if own_velocity_known else None
        cmd, _ = safe_velocity(
            tuple(pos),
            (0.0, 2.0),
            neighbours=[nb],
            max_speed_m_s=2.0,
            params=PARAMS,
            max_accel_m_s2=2.0,
            own_vel_ne_m_s=own,
        )
        acc = 1.8 * (np.array(cmd) - vel)
        acc *= min(1.0, 2.0 / max(1e-9, float(np.linalg.norm(acc))))
        vel = vel + (acc + np.array([0.0, gust_m_s2])) * dt
        pos, peer = pos + vel * dt, peer + peer_vel * dt
        least = min(least, float(np.linalg.norm(peer - pos)) - required)
    return least


def test_knowing_its_own_velocity_the_filter_holds_a_vehicle_a_gust_pushes_on():
    """The barrier is on the velocity flown: a P velocity loop under a 0.5 m/s² push flies
    0.28 m/s faster than it is told. Told its own velocity, the filter asks less and the
    vehicle stays within 0.2 m of its limit; without, it drifts 0.34 m inside."""
    assert _follow(True, 0.5) > -0.2
    assert _follow(False, 0.5) < -0.3
    assert _follow(True, 0.0) > -0.01
