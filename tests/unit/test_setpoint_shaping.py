"""The agent's setpoints stay within the swarm's acceleration and speed limits, which PX4
does not enforce in offboard, and still reach the command."""

from __future__ import annotations

import numpy as np
import pytest

from flightsw.setpoint_shaping import SetpointShaper

DT = 0.05


def _fly(shaper: SetpointShaper, commands) -> tuple[np.ndarray, np.ndarray]:
    pos, vel = [], []
    for p, v in commands:
        rp, rv, ra = shaper.shape(np.array(p, float), np.array(v, float), DT)
        assert np.hypot(ra[0], ra[1]) <= shaper.max_accel_m_s2 + 1e-9
        pos.append(rp)
        vel.append(rv)
    return np.array(pos), np.array(vel)


def test_a_velocity_step_is_flown_at_the_acceleration_limit_then_tracked():
    shaper = SetpointShaper(max_accel_m_s2=2.0, max_speed_m_s=4.0)
    shaper.reset(np.zeros(3), np.zeros(3))
    t = np.arange(200) * DT
    commands = [((0.0, 2.0 * ti, -10.0), (0.0, 2.0, 0.0)) for ti in t]  # start at 2 m/s
    pos, vel = _fly(shaper, commands)
    acc = np.diff(vel[:, :2], axis=0) / DT
    assert np.hypot(acc[:, 0], acc[:, 1]).max() <= 2.0 + 1e-9
    assert vel[-1, 1] == pytest.approx(2.0, abs=0.05)
    assert pos[-1, 1] == pytest.approx(2.0 * t[-1], abs=0.6)  # caught up with the command
    assert (pos[:, 2] == -10.0).all()  # altitude passes through


def test_a_corner_and_a_far_jump_stay_within_both_limits():
    shaper = SetpointShaper(max_accel_m_s2=2.0, max_speed_m_s=4.0)
    shaper.reset(np.zeros(3), np.array([0.0, 2.0, 0.0]))
    commands = [((0.0, 2.0 * k * DT, -10.0), (0.0, 2.0, 0.0)) for k in range(40)]
    commands += [((30.0, 4.0, -10.0), (2.0, 0.0, 0.0))] * 200  # a corner, and 30 m away
    _, vel = _fly(shaper, commands)
    acc = np.diff(vel[:, :2], axis=0) / DT
    assert np.hypot(acc[:, 0], acc[:, 1]).max() <= 2.0 + 1e-9
    assert np.hypot(vel[:, 0], vel[:, 1]).max() <= 4.0 + 1e-9
