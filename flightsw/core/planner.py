"""From a raised threat to a swarm plan, and from a plan to each vehicle's setpoint.

The agent's ``step`` does not run the genetic algorithm itself: it emits a
:class:`PlanRequest` (everything the planner needs, fixed at request time) and receives the
resulting :class:`~flightsw.core.messages.PlanMsg` as an input of a later step. The shell
runs :func:`make_plan` off the control loop, so setpoints keep flowing and a replay that
feeds the logged plan back in reproduces every decision.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from flightsw.core.avoidance import GridFrame, build_problem, cell_size_m, waypoints_cells
from flightsw.core.ga import GAParams, evolve
from flightsw.core.messages import PlanMsg
from flightsw.core.tracking import predicted_position_std_m


@dataclass(frozen=True)
class PlanRequest:
    """A plan to be made: the swarm and the obstacle as predicted for ``t0_s``."""

    proposer_id: int
    epoch: int
    t0_s: float
    heading_rad: float
    reference_ne_m: tuple[float, float]
    """The swarm's reference (desired centroid) at ``t0_s``: the grid's origin."""
    vehicle_ids: tuple[int, ...]
    vehicles_ne_m: tuple[tuple[float, float], ...]
    """Where each vehicle is expected at ``t0_s``."""
    obstacle_ne_m: tuple[float, float]
    obstacle_vel_ne_m_s: tuple[float, float]
    obstacle_radius_m: float
    uncertainty_margin_m: float
    min_separation_m: float
    cruise_speed_m_s: float
    max_speed_m_s: float
    seed: int
    max_accel_m_s2: float = math.inf
    """The vehicles' horizontal acceleration limit: no turn in the plan needs more."""
    route_remaining_m: float = math.inf
    """How far the reference has left to go along the route from ``t0_s`` to the goal: the
    plan ends there at the latest (see :func:`goal_steps`)."""


def goal_steps(request: PlanRequest) -> int:
    """Whole grid steps the formation can advance before its reference reaches the goal.

    A plan is no longer than this: it would otherwise fly the swarm past its destination
    and back (an obstacle drifting along with the swarm may not be passed before the goal;
    the swarm then keeps clear of it as far as the goal and re-forms on its goal slots)."""
    cell = cell_size_m(request.min_separation_m)
    if not math.isfinite(request.route_remaining_m):
        return 10**6
    return max(0, math.floor(request.route_remaining_m / cell + 1e-9))


@dataclass(frozen=True)
class PlannerParams:
    ga: GAParams = field(default_factory=GAParams)
    commit_delay_s: float = 1.0
    """A plan starts this long after it is requested, so that every proposal reaches every
    vehicle (and is repeated) before anyone acts on it."""
    rebroadcast_s: float = 0.25
    wall_budget_s: float = 0.04
    """Planning stops after this much wall time (when the caller passes a clock): the GA
    then returns its best so far. The fast simulator passes no clock, so its runs stay
    deterministic; the agent runtime does."""
    max_horizon: int = 24
    """Steps in a plan at most (about 50 s at 2 m/s): an obstacle the swarm cannot pass within
    it (one drifting ahead of it) is planned for that far, then planned for again."""


def make_plan(
    request: PlanRequest,
    params: PlannerParams,
    clock: Callable[[], float] | None = None,
) -> PlanMsg:
    """Lay the grid, evolve the rules, and express the best as timed waypoints.

    ``clock`` (seconds, e.g. ``time.perf_counter``) bounds the planning time by
    ``params.wall_budget_s``; without it only the generation budget applies."""
    keep_going = None
    if clock is not None:
        deadline = clock() + params.wall_budget_s

        def keep_going(_generation: int) -> bool:
            return clock() < deadline

    cell = cell_size_m(request.min_separation_m)
    frame = GridFrame(
        origin_ne_m=np.asarray(request.reference_ne_m, dtype=float),
        heading_rad=request.heading_rad,
        cell_m=cell,
        step_s=cell / request.cruise_speed_m_s,
        t0_s=request.t0_s,
    )
    problem = build_problem(
        np.asarray(request.vehicles_ne_m, dtype=float),
        np.asarray(request.obstacle_ne_m, dtype=float),
        np.asarray(request.obstacle_vel_ne_m_s, dtype=float),
        request.obstacle_radius_m,
        request.uncertainty_margin_m,
        frame,
        request.min_separation_m,
        request.max_speed_m_s,
        max_horizon=max(1, min(params.max_horizon, goal_steps(request))),
        max_accel_m_s2=request.max_accel_m_s2,
    )
    result = evolve(problem, params.ga, request.seed, keep_going)
    steps = int(result.evaluation.steps[0])
    cells = waypoints_cells(problem, result.rule, min(steps, problem.horizon))
    ne = frame.to_ne_m(cells)  # (n, K+1, 2)
    return PlanMsg(
        sender_id=request.proposer_id,
        proposer_id=request.proposer_id,
        epoch=request.epoch,
        score=float(result.evaluation.fitness[0]),
        t0_s=request.t0_s,
        step_s=frame.step_s,
        vehicle_ids=request.vehicle_ids,
        waypoints_ne_m=tuple(tuple((float(p[0]), float(p[1])) for p in row) for row in ne),
        obstacle_ne_m=request.obstacle_ne_m,
        obstacle_vel_ne_m_s=request.obstacle_vel_ne_m_s,
        obstacle_radius_m=request.obstacle_radius_m,
        generations=result.generations,
    )


def plan_end_s(plan: PlanMsg) -> float:
    """When the plan reaches the highest formation disturbance."""
    return plan.t0_s + (len(plan.waypoints_ne_m[0]) - 1) * plan.step_s


def plan_setpoint(plan: PlanMsg, vehicle_id: int, t_s: float):
    """Position ``(2,)`` and velocity ``(2,)`` on the plan at ``t_s``, or None if the vehicle
    is not in it. Linear between waypoints; held at the ends."""
    if vehicle_id not in plan.vehicle_ids:
        return None
    wps = plan.waypoints_ne_m[plan.vehicle_ids.index(vehicle_id)]
    x = (t_s - plan.t0_s) / plan.step_s
    if x <= 0.0 or len(wps) == 1:
        j = 0 if x <= 0.0 else len(wps) - 1
        return np.asarray(wps[j], dtype=float), np.zeros(2)
    j = min(math.floor(x), len(wps) - 2)
    a, b = np.asarray(wps[j], dtype=float), np.asarray(wps[j + 1], dtype=float)
    frac = min(1.0, x - j)
    vel = (b - a) / plan.step_s if x < len(wps) - 1 else np.zeros(2)
    return a + frac * (b - a), vel


def plan_rank(plan: PlanMsg) -> tuple[int, float, int]:
    """Sort key of competing plans: higher epoch first, then lower score, then lower id."""
    return (-plan.epoch, plan.score, plan.proposer_id)


def plan_clearance_m(
    plan: PlanMsg,
    vehicle_id: int,
    t_s: float,
    obstacle_ne_m: np.ndarray,
    obstacle_vel_ne_m_s: np.ndarray,
    obstacle_radius_m: float,
    obstacle_cov: np.ndarray | None = None,
    k_sigma: float = 0.0,
    uncertainty_horizon_s: float = math.inf,
) -> float:
    """Smallest predicted distance from the vehicle's remaining plan to the obstacle's
    surface, the obstacle as estimated now (at ``t_s``) moving at constant velocity.

    With the estimate's covariance ``obstacle_cov`` ``(4, 4)`` (position, velocity), each
    point's distance is short of ``k_sigma`` standard deviations of the predicted obstacle
    position then (the error carried forward at most ``uncertainty_horizon_s``), the same
    margin a danger zone gets: a plan is seen to become unsafe while there is still time to
    replace it, not only once the obstacle's mean is within the safety distance."""
    if vehicle_id not in plan.vehicle_ids:
        return math.inf
    wps = np.asarray(plan.waypoints_ne_m[plan.vehicle_ids.index(vehicle_id)], dtype=float)
    times = plan.t0_s + plan.step_s * np.arange(len(wps))
    # Half-steps too: the plan moves in straight lines between waypoints.
    mid_t = 0.5 * (times[1:] + times[:-1])
    mid = 0.5 * (wps[1:] + wps[:-1])
    all_t = np.concatenate([times, mid_t])
    all_p = np.concatenate([wps, mid])
    future = all_t >= t_s
    if not future.any():
        return math.inf
    dt = all_t[future] - t_s
    obs = obstacle_ne_m[None, :] + dt[:, None] * obstacle_vel_ne_m_s[None, :]
    clearance = np.linalg.norm(all_p[future] - obs, axis=1) - obstacle_radius_m
    if obstacle_cov is not None and k_sigma > 0.0:
        clearance -= k_sigma * predicted_position_std_m(obstacle_cov, dt, uncertainty_horizon_s)
    return float(clearance.min())
