"""The last safety filter every setpoint passes, whatever the planner said.

A control-barrier-function filter on the horizontal velocity. For each neighbour j (a peer,
or a tracked obstacle) let ``h_j = |p_j − p| − R_j`` be the spare distance, with ``R_j`` the
required separation (``min_separation_m`` + a margin for a peer; obstacle radius +
``min_separation_m`` + margin for an obstacle) and ``n_j`` the unit vector towards it. The
filter keeps

    d h_j / dt = −n_j · (v − v_j) ≥ −h_j / T

i.e. the gap may close no faster than it takes ``T`` seconds to use the spare distance up: it
shrinks at most exponentially towards ``R_j`` and never crosses it while the neighbours hold
their velocities. Each constraint is a half-plane on the vehicle's velocity ``v``; the
filter returns the velocity nearest to the one the setpoint asks for inside all of them
(alternating projections, then the speed limit). Slowing down and side-stepping both come
out of that projection. When it intervenes, the setpoint becomes a pure velocity command
(position = where the vehicle is, feed-forward = the safe velocity), which a PX4 position
controller flies exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SafetyParams:
    margin_m: float = 0.5
    """Added to every required separation: room for tracking and estimation error."""
    time_constant_s: float = 1.0
    """T: how fast a gap may close towards its limit."""
    position_gain: float = 0.95
    """The autopilot's position gain (PX4 MPC_XY_P), to know the velocity a setpoint asks."""
    iterations: int = 8
    tolerance_m_s: float = 0.05
    """A change of the commanded velocity smaller than this is not an intervention."""


@dataclass(frozen=True)
class Neighbour:
    pos_ne_m: tuple[float, float]
    vel_ne_m_s: tuple[float, float]
    required_m: float
    """Centre-to-centre distance to keep."""


def commanded_velocity(
    pos_ne_m: np.ndarray, sp_pos_ne_m: np.ndarray, sp_vel_ne_m_s: np.ndarray, gain: float
) -> np.ndarray:
    """The horizontal velocity a position setpoint with feed-forward asks the autopilot for."""
    return np.asarray(sp_vel_ne_m_s, float) + gain * (
        np.asarray(sp_pos_ne_m, float) - np.asarray(pos_ne_m, float)
    )


def safe_velocity(
    pos_ne_m: np.ndarray,
    desired_ne_m_s: np.ndarray,
    neighbours: list[Neighbour],
    max_speed_m_s: float,
    params: SafetyParams,
) -> tuple[np.ndarray, int]:
    """The velocity nearest ``desired`` that keeps every barrier; and how many barriers
    were active (0: the desired velocity was already safe)."""
    v = np.asarray(desired_ne_m_s, dtype=float).copy()
    speed = math.hypot(v[0], v[1])
    if speed > max_speed_m_s:
        v *= max_speed_m_s / speed
    planes = []
    for nb in neighbours:
        d = np.asarray(nb.pos_ne_m, float) - pos_ne_m
        dist = math.hypot(d[0], d[1])
        if dist < 1e-6:
            continue
        n = d / dist
        h = dist - nb.required_m
        # n·v <= n·v_j + h/T
        bound = float(n @ np.asarray(nb.vel_ne_m_s, float)) + h / params.time_constant_s
        planes.append((n, bound))
    active = [(n, b) for n, b in planes if float(n @ v) > b + 1e-9]
    if not active:
        return v, 0
    for _ in range(params.iterations):
        moved = False
        for n, b in planes:
            excess = float(n @ v) - b
            if excess > 1e-9:
                v = v - excess * n
                moved = True
        if not moved:
            break
    speed = math.hypot(v[0], v[1])
    if speed > max_speed_m_s:
        v *= max_speed_m_s / speed
    return v, len(active)
