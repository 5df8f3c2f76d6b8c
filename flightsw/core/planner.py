"""From a raised threat to a swarm plan, and from a plan to each vehicle's setpoint.

The agent's ``step`` does not run the genetic algorithm itself: it emits a
:class:`PlanRequest` (everything the planner needs, fixed at request time) and receives the
resulting :class:`~flightsw.core.messages.PlanMsg` as an input of a later step. The shell
runs :func:`make_plan` off the control loop, so setpoints keep flowing and a replay that
feeds the logged plan back in reproduces every decision.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from flightsw.core.avoidance import (
    AvoidanceProblem,
    GridFrame,
    VerticalGrid,
    build_problem,
    cell_size_m,
    step_durations,
    waypoints_cells,
)
from flightsw.core.ga import GAParams, evolve
from flightsw.core.messages import ObstacleEstimate, PlanMsg
from flightsw.core.route import RouteProfile
from flightsw.core.threat import Threat
from flightsw.core.tracking import Track, predicted_position_std_m


@dataclass(frozen=True)
class LayeredGrid:
    """A mission's 3-D grid: the altitudes its plans may use and the vehicles' vertical
    limits (``method.grid = "3d"``)."""

    band_m: tuple[float, float]
    max_climb_m_s: float
    max_descent_m_s: float
    climb_energy_per_cell: float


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
    cell_margin_m: float = 1.0
    """The grid's cell is √2 (``min_separation_m`` + this): room for tracking error."""
    more_obstacles: tuple[ObstacleEstimate, ...] = ()
    """Further obstacles to keep clear of, as predicted for ``t0_s``: the other tracks that
    threaten or pass near the formation (see :func:`plan_request`)."""
    layered: LayeredGrid | None = None
    """A 3-D grid; None: the level one."""
    formation_alt_m: float = 0.0
    """The formation's altitude (m up): the 3-D grid's layer 0."""
    vehicles_alt_m: tuple[float, ...] = ()
    """Each vehicle's altitude (m up) expected at ``t0_s``, for a 3-D grid."""
    obstacle_altitude_band_m: tuple[float, float] | None = None
    """The altitudes the obstacle spans (None: every altitude)."""

    def obstacles(self) -> list[ObstacleEstimate]:
        """Every obstacle of the plan, the one the threat was raised for first."""
        first = ObstacleEstimate(
            ne_m=self.obstacle_ne_m,
            vel_ne_m_s=self.obstacle_vel_ne_m_s,
            radius_m=self.obstacle_radius_m,
            uncertainty_margin_m=self.uncertainty_margin_m,
            altitude_band_m=self.obstacle_altitude_band_m,
        )
        return [first, *self.more_obstacles]

    def vertical(self) -> VerticalGrid | None:
        """The 3-D grid's vertical part for this plan, or None on the level grid."""
        if self.layered is None:
            return None
        up = tuple(alt - self.formation_alt_m for alt in self.vehicles_alt_m)
        return VerticalGrid(
            formation_alt_m=self.formation_alt_m,
            drones_up_m=up if up else (0.0,) * len(self.vehicle_ids),
            band_m=self.layered.band_m,
            max_climb_m_s=self.layered.max_climb_m_s,
            max_descent_m_s=self.layered.max_descent_m_s,
            climb_energy_per_cell=self.layered.climb_energy_per_cell,
            margin_m=self.cell_margin_m,
        )


def plan_request(
    *,
    proposer_id: int,
    epoch: int,
    t0_s: float,
    reference_ne_m: np.ndarray,
    vehicles_ne_m: Mapping[int, tuple[float, float]],
    obstacle: Track,
    threat: Threat,
    route: RouteProfile,
    heading_rad: float,
    min_separation_m: float,
    max_speed_m_s: float,
    cell_margin_m: float,
    mission_seed: int,
    others: Sequence[tuple[Track, Threat]] = (),
    layered: LayeredGrid | None = None,
    formation_alt_m: float = 0.0,
    vehicles_alt_m: Mapping[int, float] | None = None,
) -> PlanRequest:
    """The request for a plan starting at ``t0_s``: the reference and the vehicles (by id)
    expected there then, the obstacle's track predicted to then, and the threat's margin of
    uncertainty (its danger radius less the obstacle and the separation); likewise each
    of ``others``, the further tracks the plan keeps clear of, with their assessments. The
    seed is a
    function of the mission's seed, the epoch and the proposer, so that proposers differ and
    a replay plans the same. ``layered``: plan on a 3-D grid about ``formation_alt_m``, the
    vehicles (by id) at ``vehicles_alt_m`` then."""
    ids = sorted(vehicles_ne_m)

    def margin_m(assessment: Threat) -> float:
        return max(
            0.0, assessment.danger_radius_m - assessment.obstacle_radius_m - min_separation_m
        )

    return PlanRequest(
        proposer_id=proposer_id,
        epoch=epoch,
        t0_s=t0_s,
        heading_rad=heading_rad,
        reference_ne_m=(float(reference_ne_m[0]), float(reference_ne_m[1])),
        vehicle_ids=tuple(ids),
        vehicles_ne_m=tuple(vehicles_ne_m[i] for i in ids),
        obstacle_ne_m=(float(obstacle.x[0]), float(obstacle.x[1])),
        obstacle_vel_ne_m_s=(float(obstacle.x[2]), float(obstacle.x[3])),
        obstacle_radius_m=threat.obstacle_radius_m,
        uncertainty_margin_m=margin_m(threat),
        min_separation_m=min_separation_m,
        cruise_speed_m_s=route.cruise_speed_m_s,
        max_speed_m_s=max_speed_m_s,
        seed=(mission_seed * 1_000_003 + epoch * 1009 + proposer_id) % (2**32),
        max_accel_m_s2=route.accel_m_s2,
        cell_margin_m=cell_margin_m,
        route_remaining_m=float(
            (np.asarray(route.goal_ne_m, float) - reference_ne_m) @ route.direction_ne
        ),
        more_obstacles=tuple(
            ObstacleEstimate(
                ne_m=(float(track.x[0]), float(track.x[1])),
                vel_ne_m_s=(float(track.x[2]), float(track.x[3])),
                radius_m=assessment.obstacle_radius_m,
                uncertainty_margin_m=margin_m(assessment),
                altitude_band_m=track.altitude_band_m,
            )
            for track, assessment in others
        ),
        layered=layered,
        # The level grid uses neither: its requests stay as they were.
        formation_alt_m=formation_alt_m if layered is not None else 0.0,
        vehicles_alt_m=tuple((vehicles_alt_m or {}).get(i, formation_alt_m) for i in ids)
        if layered is not None
        else (),
        obstacle_altitude_band_m=obstacle.altitude_band_m,
    )


def goal_steps(request: PlanRequest) -> int:
    """Whole grid steps the formation can advance before its reference reaches the goal.

    A plan is no longer than this: it would otherwise fly the swarm past its destination
    and back (an obstacle drifting along with the swarm may not be passed before the goal;
    the swarm then keeps clear of it as far as the goal and re-forms on its goal slots)."""
    cell = cell_size_m(request.min_separation_m, request.cell_margin_m)
    if not math.isfinite(request.route_remaining_m):
        return 10**6
    return max(0, math.floor(request.route_remaining_m / cell + 1e-9))


def recoverable_m(max_speed_m_s: float, cruise_speed_m_s: float, route_left_m: float) -> float:
    """Ground a vehicle behind its slot can make up before the reference, with
    ``route_left_m`` of the route left, reaches the goal: at its spare speed (top speed −
    cruise) all the way. None when the vehicles cruise at their top speed; without end on an
    endless route. What it cannot make up delays the mission anyway, so the reference may give
    that much up without delaying it (``flightsw.core.agent``)."""
    spare = max(0.0, max_speed_m_s - cruise_speed_m_s)
    if spare == 0.0:
        return 0.0
    if not math.isfinite(route_left_m):
        return math.inf
    return spare * max(0.0, route_left_m) / cruise_speed_m_s


@dataclass(frozen=True)
class PlannerParams:
    ga: GAParams = field(default_factory=GAParams)
    commit_delay_s: float = 1.0
    """A plan starts this long after it is requested, so that every proposal reaches every
    vehicle (and is repeated) before anyone acts on it."""
    rebroadcast_s: float = 0.25
    wall_budget_s: float = 0.25
    """Planning stops after this much wall time (when the caller passes a clock): the GA
    then returns its best so far. The fast simulator passes no clock, so its runs stay
    deterministic; the agent runtime does."""
    proposers: int | None = None
    """How many vehicles propose plans, the lowest-id live ones (this vehicle counted);
    ``None``: every vehicle."""
    reserve_wait_s: float = 0.5
    """A vehicle in reserve asks for a plan itself once it has needed one this long with no
    new proposal heard: a lost proposer costs this much more reaction time, no more."""
    max_horizon: int = 24
    """Steps in a plan at most (about 50 s at 2 m/s): an obstacle the swarm cannot pass within
    it (one drifting ahead of it) is planned for that far, then planned for again."""
    max_obstacles: int = 8
    """Obstacles one plan keeps clear of at most: the threat it is for and the nearest
    others."""
    keep_clear_m: float = 20.0
    """A track not raised as a threat is planned around too when its predicted path passes
    a formation slot within its danger radius plus this much: where a swerve around the
    threat could take a drone (about five cells of a grid for 2 m of separation)."""


def request_frame(request: PlanRequest) -> GridFrame:
    """The grid a request is planned on: laid at its reference, along its heading, one cell
    per cruise step from its start time."""
    cell = cell_size_m(request.min_separation_m, request.cell_margin_m)
    return GridFrame(
        origin_ne_m=np.asarray(request.reference_ne_m, dtype=float),
        heading_rad=request.heading_rad,
        cell_m=cell,
        step_s=cell / request.cruise_speed_m_s,
        t0_s=request.t0_s,
    )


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

    frame = request_frame(request)
    cell = frame.cell_m
    horizon = max(1, min(params.max_horizon, goal_steps(request)))
    problem = build_problem(
        drones_ne_m=np.asarray(request.vehicles_ne_m, dtype=float),
        obstacles=request.obstacles(),
        frame=frame,
        min_separation_m=request.min_separation_m,
        max_speed_m_s=request.max_speed_m_s,
        max_horizon=horizon,
        max_accel_m_s2=request.max_accel_m_s2,
        recoverable_m=recoverable_m(
            request.max_speed_m_s,
            request.cruise_speed_m_s,
            request.route_remaining_m - horizon * cell,
        ),
        vertical=request.vertical(),
    )
    result = evolve(problem, params.ga, request.seed, keep_going)
    steps = int(result.evaluation.steps[0])
    cells = waypoints_cells(problem, result.rule, min(steps, problem.horizon))
    cells, step_s = timed_waypoints_cells(problem, result.rule, cells, frame.step_s)
    ne = frame.to_ne_m(cells[..., :2])  # (n, K+1, 2)
    altitudes: tuple[tuple[float, ...], ...] = ()
    if problem.dims == 3:
        alts = request.formation_alt_m + cells[..., 2] * cell  # (n, K+1)
        altitudes = tuple(tuple(float(a) for a in row) for row in alts)
    return PlanMsg(
        sender_id=request.proposer_id,
        proposer_id=request.proposer_id,
        epoch=request.epoch,
        score=float(result.evaluation.fitness[0]),
        t0_s=request.t0_s,
        step_s=step_s,
        vehicle_ids=request.vehicle_ids,
        waypoints_ne_m=tuple(tuple((float(p[0]), float(p[1])) for p in row) for row in ne),
        obstacle_ne_m=request.obstacle_ne_m,
        obstacle_vel_ne_m_s=request.obstacle_vel_ne_m_s,
        obstacle_radius_m=request.obstacle_radius_m,
        generations=result.generations,
        more_obstacles=request.more_obstacles,
        altitudes_m=altitudes,
        obstacle_altitude_band_m=request.obstacle_altitude_band_m,
    )


def timed_waypoints_cells(
    problem: AvoidanceProblem, rule: np.ndarray, cells: np.ndarray, step_s: float
) -> tuple[np.ndarray, float]:
    """The plan's cells ``(n, K + 1, dims)`` at equal intervals, and the interval (s).

    Steps all last ``step_s`` unless some are slow (:attr:`AvoidanceProblem.slow_factor`
    for a diagonal, or a climb or descent faster than the vehicles' rate: multiples of 1/4):
    the path is then sampled every ``step_s / q`` (``q`` the least that makes every step a
    whole number of samples), straight between the grid's cells, so that a plan stays
    waypoints at one interval."""
    k = cells.shape[1] - 1
    if not problem.has_slow_steps or k == 0:
        return cells, step_s
    durations = step_durations(problem, rule[None, :, :k])[0]  # (K,) cruise steps
    if (durations == 1.0).all():
        return cells, step_s
    q = next(q for q in (1, 2, 4) if np.allclose(durations * q, np.round(durations * q)))
    at = np.concatenate([[0.0], np.cumsum(durations)]) * q  # each cell's sample index
    samples = np.arange(round(at[-1]) + 1, dtype=float)
    fine = np.stack(
        [np.stack([np.interp(samples, at, c[:, j]) for j in range(c.shape[1])], axis=-1)
         for c in cells]
    )  # fmt: skip
    return fine, step_s / q


def plan_end_s(plan: PlanMsg) -> float:
    """When the plan reaches the highest formation disturbance."""
    return plan.t0_s + (len(plan.waypoints_ne_m[0]) - 1) * plan.step_s


def plan_setpoint(
    plan: PlanMsg, vehicle_id: int, t_s: float
) -> tuple[np.ndarray, np.ndarray] | None:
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


def plan_altitude(plan: PlanMsg, vehicle_id: int, t_s: float) -> tuple[float, float] | None:
    """Altitude (m up) and climb rate (m/s) on a 3-D plan at ``t_s``, or None if the plan is
    level or the vehicle is not in it. Linear between waypoints; held at the ends."""
    if not plan.altitudes_m or vehicle_id not in plan.vehicle_ids:
        return None
    alts = plan.altitudes_m[plan.vehicle_ids.index(vehicle_id)]
    x = (t_s - plan.t0_s) / plan.step_s
    if x <= 0.0 or len(alts) == 1:
        return (alts[0] if x <= 0.0 else alts[-1]), 0.0
    j = min(math.floor(x), len(alts) - 2)
    frac = min(1.0, x - j)
    rate = (alts[j + 1] - alts[j]) / plan.step_s if x < len(alts) - 1 else 0.0
    return alts[j] + frac * (alts[j + 1] - alts[j]), rate


def plan_rank(plan: PlanMsg) -> tuple[int, float, int]:
    """Sort key of competing plans: higher epoch first, then lower score, then lower id."""
    return (-plan.epoch, plan.score, plan.proposer_id)


def plan_clearance_m(
    plan: PlanMsg,
    vehicle_id: int,
    *,
    t_s: float,
    obstacle_ne_m: np.ndarray,
    obstacle_vel_ne_m_s: np.ndarray,
    obstacle_radius_m: float,
    obstacle_cov: np.ndarray | None = None,
    k_sigma: float = 0.0,
    uncertainty_horizon_s: float = math.inf,
    obstacle_altitude_band_m: tuple[float, float] | None = None,
) -> float:
    """Smallest predicted distance from the vehicle's remaining plan to the obstacle's
    surface, the obstacle as estimated now (at ``t_s``) moving at constant velocity.

    With the estimate's covariance ``obstacle_cov`` ``(4, 4)`` (position, velocity), each
    point's distance is short of ``k_sigma`` standard deviations of the predicted obstacle
    position then (the error carried forward at most ``uncertainty_horizon_s``), the same
    margin a danger zone gets: a plan is seen to become unsafe while there is still time to
    replace it, not only once the obstacle's mean is within the safety distance.

    A 3-D plan passing over or under an obstacle of ``obstacle_altitude_band_m`` is as far
    from it as from the nearest point of that cylinder."""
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
    if plan.altitudes_m and obstacle_altitude_band_m is not None:
        alts = np.asarray(plan.altitudes_m[plan.vehicle_ids.index(vehicle_id)], dtype=float)
        all_alt = np.concatenate([alts, 0.5 * (alts[1:] + alts[:-1])])[future]
        bottom, top = obstacle_altitude_band_m
        gap = np.maximum(0.0, np.maximum(bottom - all_alt, all_alt - top))
        clearance = np.where(gap > 0.0, np.hypot(np.maximum(clearance, 0.0), gap), clearance)
    return float(clearance.min())
