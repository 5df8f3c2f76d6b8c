"""Setpoints a PX4 vehicle can fly within the swarm's acceleration limit.

In offboard PX4 takes position and velocity setpoints straight into its position and
velocity loops: no trajectory generator and no ``MPC_ACC_HOR`` between them, only the tilt
limit, about g at 45 degrees (``mc_pos_control/PositionControl/PositionControl.cpp``). A step
in the commanded velocity, at a corner of an avoidance plan or when a vehicle is told to
brake, becomes a step of the velocity loop's error, and the vehicle accelerates at up to
``MPC_XY_VEL_P_ACC`` times it, several times ``max_accel_m_s2``.

:class:`SetpointShaper` therefore turns the agent's commands into a reference that never
asks for more: a point that follows the command as PX4's loops would (``MPC_XY_P``,
``MPC_XY_VEL_P_ACC``), with its acceleration clamped below ``max_accel_m_s2``
(:data:`HEADROOM`) and its speed to ``max_speed_m_s``. PX4 is sent the reference's position,
velocity and acceleration (feed-forward), which it can track closely. The vertical axis
passes through: the swarm holds its altitude.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

POSITION_GAIN_1_S = 0.95
"""PX4's ``MPC_XY_P`` default (``mc_pos_control_params.c``)."""
VELOCITY_GAIN_1_S = 1.8
"""PX4's ``MPC_XY_VEL_P_ACC`` default."""
HEADROOM = 0.9
"""The reference accelerates at most this fraction of the limit: PX4's velocity loop adds
its correction of the tracking error on top of the feed-forward, about a tenth more (on the
mock's model of it; ``tools/offboard_dynamics.py``)."""


@dataclass
class SetpointShaper:
    max_accel_m_s2: float
    max_speed_m_s: float
    pos_ne_m: np.ndarray | None = None
    vel_ne_m_s: np.ndarray | None = None

    def reset(self, pos_ned_m: np.ndarray, vel_ned_m_s: np.ndarray) -> None:
        """Start the reference where the vehicle is, moving as it moves."""
        self.pos_ne_m = np.array(pos_ned_m[:2], dtype=float)
        self.vel_ne_m_s = np.array(vel_ned_m_s[:2], dtype=float)

    def shape(
        self, pos_ned_m: np.ndarray, vel_ned_m_s: np.ndarray, dt_s: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The reference ``dt_s`` after the last one, following the command
        ``(pos_ned_m, vel_ned_m_s)``; returns its position, velocity and acceleration (NED;
        the down components the command's, no vertical acceleration). The acceleration goes
        to PX4 as feed-forward, so that its velocity loop flies the reference's instead of
        catching up with a lag (which overshot the limit by two thirds)."""
        if self.pos_ne_m is None or self.vel_ne_m_s is None:
            self.reset(pos_ned_m, np.zeros(3))
        assert self.pos_ne_m is not None and self.vel_ne_m_s is not None
        cmd_pos = np.asarray(pos_ned_m, dtype=float)
        cmd_vel = np.asarray(vel_ned_m_s, dtype=float)
        want = cmd_vel[:2] + POSITION_GAIN_1_S * (cmd_pos[:2] - self.pos_ne_m)
        speed = float(np.hypot(*want))
        if speed > self.max_speed_m_s:
            want *= self.max_speed_m_s / speed
        accel = VELOCITY_GAIN_1_S * (want - self.vel_ne_m_s)
        norm = float(np.hypot(*accel))
        limit = HEADROOM * self.max_accel_m_s2
        if norm > limit:
            accel *= limit / norm

        new_vel = self.vel_ne_m_s + accel * dt_s
        self.pos_ne_m = self.pos_ne_m + 0.5 * (self.vel_ne_m_s + new_vel) * dt_s
        self.vel_ne_m_s = new_vel
        pos = np.array([self.pos_ne_m[0], self.pos_ne_m[1], cmd_pos[2]])
        vel = np.array([self.vel_ne_m_s[0], self.vel_ne_m_s[1], cmd_vel[2]])
        return pos, vel, np.array([accel[0], accel[1], 0.0])
