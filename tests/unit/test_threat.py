"""Closest point of approach, point of impact, D_impact, danger zone, against hand-worked cases."""

import numpy as np
import pytest

from flightsw.core.threat import Threat, ThreatParams, assess, closest_approach, plannable
from flightsw.core.tracking import Track, TrackerParams

TRACKER = TrackerParams()
PARAMS = ThreatParams(horizon_s=60.0, k_sigma=2.0)


def track(pos, vel, radius=3.0, sigma_m=0.0, vel_sigma_m_s=0.0):
    pos_var, vel_var = sigma_m**2 + 1e-12, vel_sigma_m_s**2 + 1e-12
    P = np.diag([pos_var, pos_var, vel_var, vel_var])
    return Track(1, np.array([*pos, *vel], float), P, 0.0, 0.0, 0.0, 10, True, radius, 1)


def assess_here(tr, **given):
    """``assess`` of track ``tr`` for one vehicle at the origin flying east at 2 m/s, at time
    0, 2 m separation (``given`` changes any of that)."""
    here = {
        "t_s": 0.0,
        "reference_ne_m": np.zeros(2),
        "planned_vel_ne_m_s": np.array([0, 2.0]),
        "slot_offsets_ne_m": np.zeros((1, 2)),
        "min_separation_m": 2.0,
        "tracker": TRACKER,
        "params": PARAMS,
    }
    return assess(tr, **(here | given))


def test_head_on():
    # Swarm (one slot) at the origin going east at 2 m/s; obstacle 50 m east coming at 1 m/s.
    th = assess_here(
        track((0, 50), (0, -1)),
    )
    assert th.time_to_impact_s == pytest.approx(50 / 3)
    assert th.miss_distance_m == pytest.approx(0.0, abs=1e-9)
    assert th.point_of_impact_ne_m == pytest.approx((0.0, 50 - 50 / 3))
    assert th.d_impact_m == pytest.approx(50 - 50 / 3)
    assert th.danger_radius_m == pytest.approx(3.0 + 2.0, abs=1e-3)
    assert th.raised


def test_offset_pass_uses_the_closest_slot():
    slots = np.array([[0.0, 0.0], [-6.0, -6.0], [6.0, -6.0]])  # apex and two wings (n, e)
    # Obstacle 7 m north of the route, coming west: it passes 1 m from the north wing.
    th = assess_here(
        track((7.0, 40.0), (0.0, -1.0)),
        planned_vel_ne_m_s=np.array([0.0, 2.0]),
        slot_offsets_ne_m=slots,
    )
    assert th.closest_slot == 2
    assert th.miss_distance_m == pytest.approx(1.0)
    assert th.time_to_impact_s == pytest.approx(46.0 / 3.0)
    assert th.raised


def test_parallel_motion_keeps_todays_distance():
    # Same velocity as the swarm, 10 m abeam: CPA is now and stays 10 m.
    th = assess_here(
        track((10.0, 0.0), (0.0, 2.0)),
        planned_vel_ne_m_s=np.array([0.0, 2.0]),
    )
    assert th.time_to_impact_s == 0.0
    assert th.miss_distance_m == pytest.approx(10.0)
    assert not th.raised


def test_obstacle_moving_away():
    th = assess_here(
        track((0.0, 20.0), (0.0, 5.0)),
        planned_vel_ne_m_s=np.array([0.0, 2.0]),
    )
    assert th.time_to_impact_s == 0.0
    assert th.miss_distance_m == pytest.approx(20.0)
    assert th.d_impact_m == pytest.approx(20.0)
    assert not th.raised


def test_beyond_the_horizon_is_no_threat():
    far = ThreatParams(horizon_s=10.0)
    th = assess_here(
        track((0, 500), (0, -1)),
        params=far,
    )
    assert th.time_to_impact_s == 10.0 and not th.raised


def test_uncertainty_widens_the_danger_zone():
    sure = assess_here(
        track((6.5, 40.0), (0, -1)),
    )
    unsure = assess_here(
        track((6.5, 40.0), (0, -1), sigma_m=1.0),
    )
    assert not sure.raised and unsure.raised
    assert unsure.danger_radius_m == pytest.approx(sure.danger_radius_m + 2.0, abs=1e-3)


def test_closest_approach_vectorised():
    t, miss = closest_approach(np.array([[10.0, 0.0], [10.0, 3.0]]), np.array([-1.0, 0.0]), 60)
    assert np.allclose(t, [10.0, 10.0]) and np.allclose(miss, [0.0, 3.0])


def test_velocity_uncertainty_is_carried_forward_at_most_the_uncertainty_horizon():
    # Velocity known to 0.3 m/s (1 sigma), position exactly. An obstacle the swarm overtakes
    # at 1 m/s relative, 40 m ahead: impact in 40 s; its error is carried forward 8 s only.
    def danger(ahead_m: float, params: ThreatParams) -> Threat:
        slow = track((0.0, ahead_m), (0.0, 1.0), vel_sigma_m_s=0.3)
        return assess_here(
            slow,
            planned_vel_ne_m_s=np.array([0.0, 2.0]),
            params=params,
        )

    capped = danger(40.0, PARAMS)
    assert capped.time_to_impact_s == pytest.approx(40.0)
    horizon = PARAMS.uncertainty_horizon_s
    assert capped.danger_radius_m == pytest.approx(3.0 + 2.0 + 2.0 * 0.3 * horizon, abs=1e-3)
    open_loop = danger(40.0, ThreatParams(horizon_s=60.0, uncertainty_horizon_s=60.0))
    assert open_loop.danger_radius_m == pytest.approx(3.0 + 2.0 + 2.0 * 0.3 * 40.0, abs=1e-3)
    # Within the uncertainty horizon the error is carried to the impact itself.
    near = danger(5.0, PARAMS)
    assert near.time_to_impact_s == pytest.approx(5.0)
    assert near.danger_radius_m == pytest.approx(3.0 + 2.0 + 2.0 * 0.3 * 5.0, abs=1e-3)


def test_a_track_is_plannable_once_its_velocity_settles_or_its_impact_is_near():
    vague = track((50.0, 0.0), (0.0, -1.0), vel_sigma_m_s=1.0)
    sharp = track((50.0, 0.0), (0.0, -1.0), vel_sigma_m_s=0.1)
    assert not plannable(vague, 10.0, PARAMS)
    assert plannable(vague, PARAMS.urgent_s, PARAMS)
    assert plannable(sharp, 10.0, PARAMS)


def threat(track_id, raised, miss_m, danger_m=6.0, impact_s=10.0):
    return Threat(track_id, raised, impact_s, (0.0, 0.0), 0.0, danger_m, miss_m, 0, 3.0)


def test_a_plan_keeps_clear_of_the_raised_threats_then_the_near_tracks():
    """Besides the most urgent threat: the other raised ones, soonest impact first, then the
    tracks passing within their danger radius plus ``keep_clear_m``, closest first; far ones
    not; ``max_obstacles`` in all."""
    from flightsw.core.agent import _other_obstacles
    from flightsw.core.planner import PlannerParams

    urgent = threat(1, True, 1.0, impact_s=5.0)
    threats = [
        urgent,
        threat(2, False, 6.0 + 19.0),  # near: 19 m beyond its danger radius
        threat(3, True, 2.0, impact_s=20.0),
        threat(4, False, 6.0 + 25.0),  # far
        threat(5, True, 3.0, impact_s=8.0),
        threat(6, False, 6.0 + 1.0),
    ]
    params = PlannerParams(keep_clear_m=20.0)
    assert [th.track_id for th in _other_obstacles(urgent, threats, params)] == [5, 3, 6, 2]
    capped = PlannerParams(keep_clear_m=20.0, max_obstacles=3)
    assert [th.track_id for th in _other_obstacles(urgent, threats, capped)] == [5, 3]
