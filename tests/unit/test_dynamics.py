"""The PX4-like multicopter model keeps its limits and tracks its setpoints."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sitl.dynamics import Multicopter, MulticopterParams, MulticopterState

DT = 0.01


def fly(model, state, seconds, pos_sp, vel_ff=None):
    speeds, accels = [], []
    for _ in range(int(seconds / DT)):
        state = model.step(state, DT, pos_sp, vel_ff)
        speeds.append(np.hypot(state.vel_ned_m_s[:, 0], state.vel_ned_m_s[:, 1]))
        accels.append(np.hypot(state.acc_ned_m_s2[:, 0], state.acc_ned_m_s2[:, 1]))
    return state, np.array(speeds), np.array(accels)


@settings(max_examples=40)
@given(
    vmax=st.floats(0.5, 15.0),
    amax=st.floats(0.5, 8.0),
    target=st.tuples(st.floats(-300, 300), st.floats(-300, 300)),
)
def test_limits_hold_for_any_step(vmax, amax, target):
    params = MulticopterParams(MPC_XY_VEL_MAX=vmax, MPC_ACC_HOR=amax)
    model = Multicopter(params, 1)
    state = MulticopterState.at_rest(np.array([[0.0, 0.0, -10.0]]))
    sp = np.array([[target[0], target[1], -10.0]])
    _, speeds, accels = fly(model, state, 6.0, sp)
    assert accels.max() <= amax + 1e-9
    # PX4's velocity loop overshoots its clamp a little; 5 % is well inside what PX4 shows.
    assert speeds.max() <= vmax * 1.05 + 1e-9


def test_reaches_and_holds_a_position():
    model = Multicopter(MulticopterParams(), 1)
    state = MulticopterState.at_rest(np.zeros((1, 3)))
    sp = np.array([[20.0, -10.0, -5.0]])
    state, _, _ = fly(model, state, 30.0, sp)
    assert np.allclose(state.pos_ned_m, sp, atol=0.05)
    assert np.allclose(state.vel_ned_m_s, 0.0, atol=0.05)


def test_climb_and_descent_limits():
    params = MulticopterParams(MPC_Z_VEL_MAX_UP=2.0, MPC_Z_VEL_MAX_DN=1.0)
    model = Multicopter(params, 2)
    state = MulticopterState.at_rest(np.array([[0, 0, -20.0], [0, 0, -20.0]]))
    sp = np.array([[0, 0, -60.0], [0, 0, 0.0]])  # one climbs, one descends
    vz = []
    for _ in range(int(10 / DT)):
        state = model.step(state, DT, sp)
        vz.append(state.vel_ned_m_s[:, 2].copy())
    vz = np.array(vz)
    assert vz[:, 0].min() >= -2.0 * 1.05 and vz[:, 0].min() < -1.9
    assert vz[:, 1].max() <= 1.0 * 1.05 and vz[:, 1].max() > 0.95


def test_velocity_feed_forward_tracks_a_moving_setpoint_without_lag():
    model = Multicopter(MulticopterParams(), 1)
    v = np.array([[2.0, 0.0, 0.0]])
    state = MulticopterState(np.zeros((1, 3)), v.copy())
    t = 0.0
    for _ in range(int(20 / DT)):
        state = model.step(state, DT, v * t, v)
        t += DT
    assert np.allclose(state.pos_ned_m, v * t, atol=1e-6)


def test_nan_position_means_velocity_control():
    model = Multicopter(MulticopterParams(), 1)
    state = MulticopterState.at_rest(np.zeros((1, 3)))
    sp = np.array([[np.nan, np.nan, 0.0]])
    state, _, _ = fly(model, state, 10.0, sp, np.array([[1.0, -1.0, 0.0]]))
    assert np.allclose(state.vel_ned_m_s[0, :2], [1.0, -1.0], atol=1e-3)


def test_parameters_are_per_vehicle():
    slow = MulticopterParams(MPC_XY_VEL_MAX=1.0)
    model = Multicopter([MulticopterParams(), slow], 2)
    state = MulticopterState.at_rest(np.zeros((2, 3)))
    sp = np.array([[100.0, 0, 0], [100.0, 0, 0]])
    _, speeds, _ = fly(model, state, 10.0, sp)
    assert speeds[:, 0].max() > 5.0
    assert speeds[:, 1].max() <= 1.05


def test_unknown_parameter_is_refused():
    with pytest.raises(KeyError, match="MPC_NOPE"):
        MulticopterParams().with_values(MPC_NOPE=1.0)


def test_noise_is_seeded():
    params = MulticopterParams(accel_noise_m_s2=0.5)
    runs = []
    for _ in range(2):
        model = Multicopter(params, 1, rng=np.random.default_rng(42))
        state = MulticopterState.at_rest(np.zeros((1, 3)))
        state, _, _ = fly(model, state, 2.0, np.zeros((1, 3)))
        runs.append(state.pos_ned_m.copy())
    assert np.array_equal(runs[0], runs[1])
    assert not np.allclose(runs[0], 0.0)
