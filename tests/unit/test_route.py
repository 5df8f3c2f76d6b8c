import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from flightsw.core.route import RouteProfile


@given(
    length=st.floats(0.5, 2000.0),
    v=st.floats(0.2, 15.0),
    a=st.floats(0.2, 8.0),
)
def test_profile_respects_limits_and_ends_at_goal(length, v, a):
    r = RouteProfile(np.zeros(2), np.array([0.0, length]), v, a)
    ts = np.linspace(0.0, r.duration_s, 400)
    s_v = np.array([r.distance_m(t) for t in ts])
    assert np.all(s_v[:, 1] <= v + 1e-9)
    assert np.all(np.diff(s_v[:, 0]) >= -1e-9)
    accel = np.abs(np.diff(s_v[:, 1])) / np.diff(ts)
    assert np.all(accel <= a * (1 + 1e-6) + 1e-9)
    pos, vel = r.reference(r.duration_s + 1.0)
    assert np.allclose(pos, [0.0, length]) and np.allclose(vel, 0.0)


def test_trapezoid_duration():
    r = RouteProfile(np.zeros(2), np.array([332.0, 0.0]), 2.0, 2.0)
    assert r.duration_s == pytest.approx(166.0 + 1.0)
    pos, vel = r.reference(50.0)
    assert vel == pytest.approx([2.0, 0.0])
    assert pos[0] == pytest.approx(2.0 * 50.0 - 1.0)


def test_the_kept_reference_is_read_only_and_answers_only_its_instant():
    """Vehicles share the last reference asked for: it cannot be written to, and another
    instant is computed afresh."""
    r = RouteProfile(np.zeros(2), np.array([0.0, 100.0]), 2.0, 1.0)
    pos, vel = r.reference(10.0)
    with pytest.raises(ValueError):
        pos[0] = 1.0
    with pytest.raises(ValueError):
        vel[0] = 1.0
    again, _ = r.reference(10.0)
    later, _ = r.reference(20.0)
    assert again is pos
    assert later[1] > pos[1]
    assert r.reference(10.0)[0][1] == pos[1]
