"""The paper's equations (1)-(3), over a window, and the three-way motion classification."""

import math

import numpy as np
import pytest

from flightsw.core.paper_estimate import Motion, filter_motion, paper_estimate
from flightsw.core.tracking import TrackerParams, TrackerState, confirmed_tracks, ingest
from tests.unit.perception_helpers import detection


def test_equations_by_hand():
    first = paper_estimate(None, detection((0.0, 0.0), (30.0, 0.0), 0.0))
    # The UAV flies at 2 m/s straight at the obstacle, which closes at 2 m/s: in 0.1 s the
    # range drops by 0.4 m.
    second = paper_estimate(first, detection((0.2, 0.0), (29.8, 0.0), 0.1, observer_vel=(2.0, 0.0)))
    assert second.d_uav_m == pytest.approx(0.2)  # (1)
    assert second.d_obs_m == pytest.approx(30.0 - 0.2 - 29.6)  # (2)
    assert second.v_obs_m_s == pytest.approx(2.0)  # (3)
    assert second.dt_s == pytest.approx(0.1)
    assert second.motion is Motion.APPROACHING
    assert second.velocity_ne_m_s == pytest.approx((-2.0, 0.0))


@pytest.mark.parametrize(
    ("obstacle_vel", "expected"),
    [
        ((0.0, 0.0), Motion.STATIONARY),
        ((0.0, -1.0), Motion.APPROACHING),
        ((0.0, 3.0), Motion.RECEDING),  # faster than the UAV: the range grows
        ((0.0, 1.0), Motion.RECEDING),  # slower than the UAV: the range shrinks, yet it recedes
    ],
)
def test_both_estimates_classify_motion(obstacle_vel, expected):
    uav_vel = (0.0, 2.0)
    params = TrackerParams()
    state, paper = TrackerState(), None
    for k in range(40):
        t = k / 10.0
        uav = (0.0, uav_vel[1] * t)
        obst = (0.0, 30.0 + obstacle_vel[1] * t)
        det = detection(uav, obst, t, seq=k, observer_vel=uav_vel)
        paper = paper_estimate(paper, det)
        state = ingest(state, [det], t, params)
    assert paper.motion is expected
    (track,) = confirmed_tracks(state, t, params)
    assert filter_motion(track.x[:2].tolist(), track.x[2:].tolist(), uav) is expected


def returns(window_s, seconds=3.0, range_sigma_m=0.0, seed=0, obstacle_vel=(-2.0, 2.0)):
    """Equation (3) over ``window_s`` return by return at 10 Hz, and the true radial speed:
    the observer flies (1, 2) m/s, the obstacle (v, 2) m/s from 30 m due north of it, so the
    line of sight stays north and the obstacle's speed along it is v (-2 m/s: closing)."""
    rng = np.random.default_rng(seed)
    observer_vel, rate_hz = (1.0, 2.0), 10.0
    estimates, estimate = [], None
    for k in range(round(seconds * rate_hz) + 1):
        t = k / rate_hz
        uav = (observer_vel[0] * t, observer_vel[1] * t)
        obst = (30.0 + obstacle_vel[0] * t, obstacle_vel[1] * t)
        noise = float(rng.normal(0.0, range_sigma_m)) if range_sigma_m else 0.0
        det = detection(uav, obst, t, seq=k, observer_vel=observer_vel, range_offset_m=noise)
        estimate = paper_estimate(estimate, det, window_s)
        estimates.append(estimate)
    return estimates, obstacle_vel[0]


@pytest.mark.parametrize("window_s", [0.1, 1.0, 1.5])
def test_window_recovers_the_true_radial_speed_without_noise(window_s):
    estimates, true_radial = returns(window_s)
    known = [e for e in estimates if math.isfinite(e.v_obs_m_s)]
    # Unknown until a return a window old exists, then differenced over that span.
    assert len(known) == len(estimates) - round(window_s * 10)
    for e in known:
        assert e.dt_s == pytest.approx(window_s)
        assert e.radial_speed_m_s == pytest.approx(true_radial, abs=1e-6)
        assert e.d_uav_m == pytest.approx(1.0 * window_s)  # (1): 1 m/s along the line of sight
        assert e.motion is Motion.APPROACHING
        assert len(e.history) == round(window_s * 10) + 1  # no more returns kept than needed


def test_a_window_of_one_scan_is_the_consecutive_form():
    one_scan, _ = returns(0.1, range_sigma_m=0.2, seed=3)
    consecutive, _ = returns(0.0, range_sigma_m=0.2, seed=3)
    assert [e.v_obs_m_s for e in one_scan[1:]] == pytest.approx(
        [e.v_obs_m_s for e in consecutive[1:]], abs=1e-9
    )


def test_the_window_divides_the_range_noise_by_its_length():
    # Two independent range errors over Δt: σ_v = √2 σ_r / Δt, 2.83 m/s at 0.1 s, 0.28 at 1 s.
    sigma_r = 0.2
    spread = {}
    for window_s in (0.1, 1.0):
        estimates, true_radial = returns(
            window_s, seconds=300.0, range_sigma_m=sigma_r, seed=7, obstacle_vel=(1.05, 2.0)
        )  # receding at 0.05 m/s relative: 45 m away after 300 s
        err = [e.radial_speed_m_s - true_radial for e in estimates if math.isfinite(e.v_obs_m_s)]
        spread[window_s] = float(np.sqrt(np.mean(np.square(err))))
        assert spread[window_s] == pytest.approx(math.sqrt(2.0) * sigma_r / window_s, rel=0.1)
    assert spread[0.1] / spread[1.0] == pytest.approx(10.0, rel=0.15)
