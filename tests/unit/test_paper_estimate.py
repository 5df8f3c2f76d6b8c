"""The paper's equations (1)-(3) and the three-way motion classification."""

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
