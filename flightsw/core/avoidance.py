"""The cellular-automaton model of collision avoidance (paper §2.2, Algorithm 3).

When a threat is raised, a bounded grid of identical square cells is laid around the danger
zone, aligned with the swarm's direction of travel: cell coordinates are (u, w) = (forward,
right) in cells, from the swarm's reference at the plan's start time. One time step is the
time to cross one cell at cruise speed, so "straight on" keeps the swarm at cruise.

Each step a drone stays or moves to one of its 8 neighbours. Energy, as in the paper, is 0
for a drone that stays in its position, 1 per cardinal and 2 per inter-cardinal move —
counted in the formation, which moves on one cell a step: a drone's position is its place in
the formation, so straight on costs 0, a diagonal step (one lane over, keeping up) 1, a
sideways step or a hover (falling a cell behind) 1 + the lane change, a step back 2 or 3
(:data:`MOVE_ENERGY`, the L1 length of the move relative to the formation's). Counted on the
fixed grid instead, a hover would be free and the GA would park every drone whose timing does
not set the plan's time; yet a hovering multicopter draws more power than one cruising (168 W
against 163 W at 2 m/s in ``flightsw/core/energy.py``'s model) and has the lost cell to catch up.
A candidate solution is a rule (move sequence) per drone.
It is scored by the paper's time — steps until the *highest formation disturbance*, when
every drone has passed the line through the obstacle's centre perpendicular to the swarm's
velocity (with the obstacle's radius and the safety distance as margin) — its total energy,
its deviation from the formation then, and penalties for any conflict.

Only the drones the obstacle would meet have to pass it. A drone whose straight-on path at
cruise never comes within the inflated radius (plus half a cell diagonal, for the rounding of
its start to a cell) of the obstacle's predicted path — closest approach over all future
time, not only the grid's horizon — counts as past whenever it is in its formation cell: it
has nothing to get past, and re-formation will not move it. In a wide formation that an
obstacle crosses at one wing, the far wing need not wait until the obstacle has swept past it
(which for a slow crossing took longer than the horizon and left the plan unfinished), and
the rest of the swarm is free the moment the drones in the obstacle's way are past it. If
the grid's rounding leaves no drone in the obstacle's way, every drone has to pass it, as in
the paper.

Several obstacles. A problem holds every obstacle the plan keeps clear of, the one the
threat was raised for first (:class:`GridObstacle`, each with its own inflated radius, pass
line and drones in its way). A drone inside any of them is a conflict; the highest
disturbance is the first step at which every drone is done with every obstacle someone has
to pass (past it, or, if not in its way, in its formation cell). Only the first obstacle is
in everyone's way when the rounding leaves it in no one's; a further obstacle in no one's
way is only kept clear of.

"Perpendicular to the swarm's velocity" is the paper's case, an obstacle coming the other
way. In general the line is perpendicular to the swarm's velocity *relative to the
obstacle* (:func:`pass_direction`): for an oncoming obstacle the two agree; for one that
crosses or drifts along with the swarm, the swarm has passed it once it has moved through
the swarm, instead of once the swarm has overtaken it, which a swarm at cruise speed may
never do. The conflicts:

- a drone inside the inflated obstacle (radius + safety distance + uncertainty margin), at a
  step or half-way between two, the obstacle moving with its track's prediction;
- two drones in one cell; two drones whose moves share a midpoint (they swap cells or cross
  diagonals in one step); a drone moving into the cell another leaves in the same step along
  a different direction (they pass 1/√5 cell apart mid-step);
- a move faster than the vehicles' maximum speed, a drone leaving the grid;
- a turn sharper than the vehicles' acceleration allows within a step: consecutive moves
  (the first one after straight on, the swarm at cruise) whose velocities differ by more
  than ``max_accel · step``. At 2 m/s and 2 m/s² that is a diagonal step reversed or turned
  through 135°; a vehicle told to fly one overshoots its plan by metres.

Slow steps. A diagonal cell step at cruise is √2 × cruise; with less speed margin than that
(``max_speed_m_s < √2 · cruise``) it cannot be flown in a cruise step. A step in which some
drone moves diagonally then lasts longer, ``slow_factor`` cruise steps (the least multiple of
1/4 that brings the diagonal within the top speed: 1.5 at margin 1.0, 1.25 at 1.25), and the
whole swarm flies it slower: the drones' paths, and with them every conflict between drones,
are those of the cruise grid, only the obstacle (predicted to each step's time) moves further
in such a step. The plan's time counts it, in cruise steps. Counting the diagonal as a conflict
instead left only sideways steps, each of which drops that drone a whole cell behind the
formation: at margin 1.0 (cruise at top speed) ground that is never made up.

Lost ground. With little speed margin the formation cannot make up, before its goal, what the
plan leaves it behind its reference; the reference gives that ground up and the mission is
late by it. The fitness counts it (``FitnessWeights.lost_ground``, per cell beyond what the
swarm can still make up, :attr:`AvoidanceProblem.recoverable_cells`): the ground the rearmost
drone is behind the formation on the reference, the drones matched to the formation's depths
front to front (reassignment absorbs what the depths of the slots differ by).

Cell size. Drones sit on cell centres at each step and move in straight lines between them.
Over every pair of moves that makes none of the conflicts above (enumerated exhaustively in
the tests), two drones come no closer than ``cell/√2`` mid-step (a diagonal move past a drone
on the corner), so the cell is
``√2 · (min_separation_m + tracking margin)``: any two conflict-free rules keep
``min_separation_m`` throughout, with room for the vehicles' tracking error
(1 m by default, ``method.cell_margin_m`` in flight; a multicopter turning a corner of its
plan lags by about that at 2 m/s²).

Everything here is pure and vectorised over a population of candidates.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from functools import cached_property
from typing import Any, cast

import numpy as np

from flightsw.core.energy import GRAVITY_M_S2
from flightsw.core.messages import ObstacleEstimate

# Moves in (forward, right) cells: stay, then clockwise from straight on.
MOVES = np.array(
    [[0, 0], [1, 0], [1, 1], [0, 1], [-1, 1], [-1, 0], [-1, -1], [0, -1], [1, -1]], dtype=np.int64
)
MOVE_ENERGY: np.ndarray = np.abs(MOVES - MOVES[1]).sum(axis=1)
"""Per move, the L1 length of the move relative to the formation's (one cell straight on):
stay 1, straight on 0, forward diagonal 1, sideways 2, back diagonal 3, back 2."""
STAY, FORWARD, FORWARD_RIGHT, RIGHT, LEFT, FORWARD_LEFT = 0, 1, 2, 3, 7, 8
DIAGONAL = np.abs(MOVES).sum(axis=1) == 2
"""The inter-cardinal moves (√2 cells a step)."""
TURN2: np.ndarray = ((MOVES[:, None, :] - MOVES[None, :, :]) ** 2).sum(axis=2)
"""``TURN2[a, b]``: squared change of velocity (cells per step) from move a to move b."""

MOVES_3D = np.concatenate([
    np.column_stack([MOVES, np.zeros(len(MOVES), dtype=np.int64)]),
    np.array([[1, 0, 1], [1, 0, -1], [0, 0, 1], [0, 0, -1]], dtype=np.int64),
])  # fmt: skip
"""The 3-D grid's moves in (forward, right, up) cells: the nine level ones (same indices as
:data:`MOVES`), then climb and descend one layer while keeping up with the formation
(:data:`CLIMB`, :data:`DESCEND`) or while falling a cell behind it (straight up, down)."""
CLIMB, DESCEND = 9, 10
HORIZONTAL_3D = np.array([*range(len(MOVES)), FORWARD, FORWARD, STAY, STAY], dtype=np.int64)
"""Per 3-D move, the level move (index into :data:`MOVES`) it makes over the ground."""


@dataclass(frozen=True)
class FitnessWeights:
    """How the GA trades the paper's terms. Time dominates, as in the paper."""

    time: float = 10.0
    energy: float = 1.0
    deviation: float = 0.5
    conflict: float = 1000.0
    not_passed: float = 500.0
    clearance: float = 0.02
    """At most this much for keeping close to the inflated obstacle (the mean over drones of
    each one's closest clearance short of ``clearance_cap_cells``, as a fraction of it): a
    tie-breaker, smaller than any difference the other terms make, so that of two equally
    fast and frugal plans (passing either side of an obstacle just off the route) the one
    with more room is flown, whatever the noise in the track."""
    clearance_cap_cells: float = 2.0
    lost_ground: float = 10.0
    """Per cell of ground the reference has to give up after the plan (beyond
    :attr:`AvoidanceProblem.recoverable_cells`): a cruise step of mission time, as heavy as a
    step of the plan's time."""


@dataclass(frozen=True)
class GridObstacle:
    """One obstacle as the grid sees it, moving at constant velocity. Cell units."""

    cells: np.ndarray
    """``(H + 1, 2)`` float: the centre at each cruise step (and its motion between)."""
    inflated_radius_cells: float
    """Obstacle radius + safety distance + uncertainty margin, in cells."""
    pass_margin_cells: float
    """Obstacle radius + safety distance: how far past its centre line a drone must be."""
    pass_direction: tuple[float, float] = (1.0, 0.0)
    """Unit vector (forward, right) the obstacle's line is perpendicular to: a drone has
    passed once its position along it exceeds the obstacle's plus the margin."""
    must_pass: np.ndarray | None = None
    """``(n,)`` bool: the drones the obstacle would meet flying straight on (see
    :func:`in_the_way`); the others count as past while in their formation cell. None: all.
    None of them: the obstacle is only kept clear of (it is in no drone's way)."""
    band_cells: tuple[float, float] | None = None
    """On a 3-D grid, the layers (cells up from the formation's altitude) the inflated
    obstacle spans, bottom and top, exclusive: a drone above or below them is clear of it.
    None: it spans every altitude (the 2-D grid's obstacle)."""

    def at(self, elapsed_steps: float | np.ndarray) -> np.ndarray:
        """The centre ``(..., 2)`` at ``elapsed_steps`` (any shape, cruise steps from the
        plan's start), moving at the constant velocity of :attr:`cells`."""
        oc = self.cells
        vel = (oc[-1] - oc[0]) / (len(oc) - 1) if len(oc) > 1 else np.zeros(2)
        centre: np.ndarray = oc[0] + np.asarray(elapsed_steps, dtype=float)[..., None] * vel
        return centre

    def lines(self, elapsed_steps: np.ndarray | None = None) -> np.ndarray:
        """Where, along :attr:`pass_direction`, a drone is past the obstacle: ``(H + 1,)``
        at each cruise step, or at ``elapsed_steps`` (any shape, cruise steps)."""
        d = np.asarray(self.pass_direction)
        obs = self.cells if elapsed_steps is None else self.at(elapsed_steps)
        lines: np.ndarray = obs @ d + self.pass_margin_cells
        return lines

    def must_pass_mask(self, n: int) -> np.ndarray:
        if self.must_pass is None:
            return np.ones(n, dtype=bool)
        return np.asarray(self.must_pass, dtype=bool)


@dataclass(frozen=True)
class AvoidanceProblem:
    """One threat, as the grid sees it: the drones and every obstacle the plan must keep
    clear of, the most urgent first. Cell units unless named otherwise."""

    start_cells: np.ndarray
    """``(n, 2)`` int: each drone's cell at step 0."""
    obstacles: tuple[GridObstacle, ...]
    horizon: int
    """H, steps in a rule."""
    half_width_cells: int
    """The grid spans w in [-half_width, half_width]."""
    diagonal_allowed: bool
    """False when a diagonal move (√2 cells per step) would exceed the maximum speed even in a
    slow step (:attr:`slow_factor`)."""
    weights: FitnessWeights = field(default_factory=FitnessWeights)
    max_turn_cells: float = math.inf
    """The largest change of velocity between consecutive moves, cells per step, that the
    vehicles' acceleration allows in one step (``max_accel · step_s² / cell``)."""
    slow_factor: float = 1.0
    """How many cruise steps a step lasts in which some drone moves diagonally: 1 when a
    diagonal step at cruise is within the top speed, else the swarm slows down for that step
    (see the module's notes). The obstacles then move at constant velocity: their cells at
    fractional cruise steps lie on the lines through their ``cells``."""
    recoverable_cells: float = math.inf
    """Ground (cells) the formation can still make up after the plan before its goal, flying
    faster than cruise; any more the reference gives up (scored by
    ``FitnessWeights.lost_ground``). Infinite: none is ever lost."""
    layers: tuple[int, int] = (0, 0)
    """On a 3-D grid (``start_cells`` ``(n, 3)``), the lowest and the highest layer a drone
    may fly in, in cells up from the formation's altitude; a drone outside is a conflict,
    as one leaving the grid sideways is."""
    move_steps: np.ndarray | None = None
    """On a 3-D grid, per move (:data:`MOVES_3D`), the cruise steps it takes at the vehicles'
    limits (horizontal speed, climb and descent rate; ``math.inf``: it cannot be flown in
    two). None on the 2-D grid: :attr:`slow_factor` for a diagonal move, else one."""
    climb_energy_per_cell: float = 0.0
    """The work against gravity of climbing one layer, in the grid's unit of energy (one
    cell flown at cruise): ``m g v / P(v)`` at cruise speed v (:func:`climb_energy_per_cell`)."""

    @property
    def dims(self) -> int:
        """2 for the level grid, 3 with altitude layers."""
        return int(self.start_cells.shape[1])

    @cached_property
    def moves(self) -> np.ndarray:
        """``(M, dims)``: the moves a gene indexes."""
        return MOVES if self.dims == 2 else MOVES_3D

    @cached_property
    def horizontal_moves(self) -> np.ndarray:
        """``(M,)``: per move, the level move (index into :data:`MOVES`) it makes."""
        return np.arange(len(MOVES)) if self.dims == 2 else HORIZONTAL_3D

    @cached_property
    def move_energy(self) -> np.ndarray:
        """``(M,)``: the paper's energy of each move, counted in the formation (its L1
        length relative to one cell straight on), a climb adding the work against gravity
        (a descent recovers none)."""
        if self.dims == 2:
            return MOVE_ENERGY
        relative = np.abs(MOVES_3D - MOVES_3D[FORWARD]).sum(axis=1).astype(float)
        energy: np.ndarray = relative + self.climb_energy_per_cell * np.maximum(MOVES_3D[:, 2], 0)
        return energy

    @cached_property
    def steps_of_move(self) -> np.ndarray:
        """``(M,)``: cruise steps each move takes (``math.inf``: it cannot be flown)."""
        if self.move_steps is not None:
            return np.asarray(self.move_steps, dtype=float)
        diagonal = self.slow_factor if self.diagonal_allowed else math.inf
        steps: np.ndarray = np.where(DIAGONAL, diagonal, 1.0)
        return steps

    @cached_property
    def move_duration(self) -> np.ndarray:
        """``(M,)``: :attr:`steps_of_move`, a move that cannot be flown counted as one step
        (it is a conflict anyway)."""
        steps = self.steps_of_move
        duration: np.ndarray = np.where(np.isfinite(steps), steps, 1.0)
        return duration

    @cached_property
    def forbidden_moves(self) -> np.ndarray:
        """``(M,)`` bool: moves the vehicles cannot fly within two cruise steps."""
        forbidden: np.ndarray = ~np.isfinite(self.steps_of_move)
        return forbidden

    @cached_property
    def has_slow_steps(self) -> bool:
        """Whether some move takes longer than a cruise step."""
        return bool((self.move_duration != 1.0).any())

    @cached_property
    def turn2(self) -> np.ndarray:
        """``(M, M)``: squared change of velocity (cells per step) from move a to move b."""
        if self.dims == 2:
            return TURN2
        turn2: np.ndarray = ((MOVES_3D[:, None, :] - MOVES_3D[None, :, :]) ** 2).sum(axis=2)
        return turn2

    @property
    def primary(self) -> GridObstacle:
        """The most urgent obstacle, the one the threat was raised for."""
        return self.obstacles[0]

    @property
    def n(self) -> int:
        return len(self.start_cells)

    @property
    def max_inflated_radius_cells(self) -> float:
        return max(ob.inflated_radius_cells for ob in self.obstacles)

    def to_pass(self) -> list[tuple[GridObstacle, np.ndarray]]:
        """The obstacles some drone must get past, each with who must (:attr:`GridObstacle.
        must_pass`)."""
        pairs = [(ob, ob.must_pass_mask(self.n)) for ob in self.obstacles]
        return [(ob, mask) for ob, mask in pairs if mask.any()]


@dataclass(frozen=True)
class VerticalGrid:
    """What a 3-D grid needs besides the level one: where the drones are in height, the
    altitude band the plan may use, and the vehicles' vertical limits."""

    formation_alt_m: float
    """The formation's altitude (layer 0), metres up in the swarm frame."""
    drones_up_m: tuple[float, ...]
    """Each drone's height above the formation's altitude at the plan's start."""
    band_m: tuple[float, float]
    """The lowest and highest altitude (m up) a drone may fly at during a plan."""
    max_climb_m_s: float = 3.0
    """PX4's ``MPC_Z_VEL_MAX_UP`` default."""
    max_descent_m_s: float = 1.5
    """PX4's ``MPC_Z_VEL_MAX_DN`` default."""
    climb_energy_per_cell: float = 0.0
    margin_m: float = 1.0
    """Room above and below an obstacle's measured altitudes besides the separation: the
    vehicles' height-keeping error (the grid's ``cell_margin_m``). The horizontal margin of
    the track's uncertainty does not apply: the altitudes are measured, not predicted."""

    def layers(self, cell_m: float) -> tuple[int, int]:
        """The lowest and the highest whole layer within :attr:`band_m` (never above or below
        layer 0: the formation's own altitude is always allowed)."""
        low = math.ceil((self.band_m[0] - self.formation_alt_m) / cell_m - 1e-9)
        high = math.floor((self.band_m[1] - self.formation_alt_m) / cell_m + 1e-9)
        return (min(0, low), max(0, high))


@dataclass(frozen=True)
class GridFrame:
    """How grid cells map to the swarm frame: origin, heading, cell size and step time."""

    origin_ne_m: np.ndarray
    heading_rad: float
    cell_m: float
    step_s: float
    t0_s: float

    def to_ne_m(self, cells: np.ndarray) -> np.ndarray:
        """Cell coordinates ``(..., 2)`` (forward, right) to swarm-frame (north, east)."""
        c, s = math.cos(self.heading_rad), math.sin(self.heading_rad)
        u = np.asarray(cells, dtype=float)[..., 0] * self.cell_m
        w = np.asarray(cells, dtype=float)[..., 1] * self.cell_m
        return np.stack([self.origin_ne_m[0] + c * u - s * w, self.origin_ne_m[1] + s * u + c * w],
                        axis=-1)  # fmt: skip

    def to_cells(self, ne_m: np.ndarray) -> np.ndarray:
        """Swarm-frame (north, east) ``(..., 2)`` to fractional cell coordinates."""
        c, s = math.cos(self.heading_rad), math.sin(self.heading_rad)
        d = np.asarray(ne_m, dtype=float) - self.origin_ne_m
        u = (c * d[..., 0] + s * d[..., 1]) / self.cell_m
        w = (-s * d[..., 0] + c * d[..., 1]) / self.cell_m
        return np.stack([u, w], axis=-1)


def pass_direction(obstacle_vel_cells_per_step: np.ndarray) -> tuple[float, float]:
    """The swarm's velocity relative to the obstacle, as a unit vector (forward, right); the
    swarm's own velocity is one cell a step straight on. Straight on if they barely move
    relative to each other."""
    rel = MOVES[FORWARD] - np.asarray(obstacle_vel_cells_per_step, dtype=float)
    norm = float(np.hypot(rel[0], rel[1]))
    if norm < 1e-6:
        return (1.0, 0.0)
    return (float(rel[0] / norm), float(rel[1] / norm))


def diagonal_slow_factor(step_speed_m_s: float, max_speed_m_s: float) -> float:
    """Cruise steps a step with a diagonal move lasts, for cells crossed at
    ``step_speed_m_s`` (cruise): 1 if the diagonal (√2 × that) is within ``max_speed_m_s``,
    else the least multiple of 1/4 that brings it within; ``math.inf`` beyond 2 (no diagonal)."""
    return slow_factor(math.sqrt(2.0) * step_speed_m_s, max_speed_m_s)


def slow_factor(speed_m_s: float, limit_m_s: float) -> float:
    """Cruise steps a move needing ``speed_m_s`` in one takes with ``limit_m_s``: 1 within
    the limit, else the least multiple of 1/4 that brings it within; ``math.inf`` beyond 2."""
    if speed_m_s <= limit_m_s + 1e-9:
        return 1.0
    factor = math.ceil(4.0 * speed_m_s / limit_m_s - 1e-9) / 4.0
    return factor if factor <= 2.0 else math.inf


def move_steps_3d(
    step_speed_m_s: float, max_speed_m_s: float, max_climb_m_s: float, max_descent_m_s: float
) -> np.ndarray:
    """``(M,)``: cruise steps each 3-D move (:data:`MOVES_3D`) takes, for cells crossed at
    ``step_speed_m_s`` (cruise): as long as its horizontal speed, its climb rate or its
    descent rate needs (PX4 limits them apart: ``MPC_XY_VEL_MAX``, ``MPC_Z_VEL_MAX_UP``,
    ``MPC_Z_VEL_MAX_DN``)."""
    steps = []
    for forward, right, up in MOVES_3D:
        horizontal = math.hypot(forward, right) * step_speed_m_s
        steps.append(max(
            slow_factor(horizontal, max_speed_m_s),
            slow_factor(max(up, 0) * step_speed_m_s, max_climb_m_s),
            slow_factor(max(-up, 0) * step_speed_m_s, max_descent_m_s),
        ))  # fmt: skip
    return np.asarray(steps, dtype=float)


def climb_energy_per_cell(mass_kg: float, cruise_speed_m_s: float, cruise_power_w: float) -> float:
    """The work against gravity of climbing one cell, in the grid's energy unit (one cell
    flown at cruise, ``cruise_power_w`` for ``cell / cruise_speed_m_s``): ``m g v / P(v)``,
    the same for any cell size. About 0.25 for the 20 N vehicle of
    :class:`flightsw.core.energy.RotorcraftPowerModel` at 2 m/s."""
    return mass_kg * GRAVITY_M_S2 * cruise_speed_m_s / cruise_power_w


def step_durations(problem: AvoidanceProblem, genes: np.ndarray) -> np.ndarray:
    """``(P, H)``: how many cruise steps each step of candidates ``genes`` ``(P, n, H)``
    lasts: as long as its slowest drone's move takes (:attr:`AvoidanceProblem.slow_factor`
    where some drone moves diagonally on the 2-D grid)."""
    durations: np.ndarray = problem.move_duration[genes].max(axis=1)
    return durations


def in_the_way(
    start_cells: np.ndarray,
    obstacle_cells: np.ndarray,
    obstacle_vel_cells_per_step: np.ndarray,
    inflated_radius_cells: float,
    all_if_none: bool = True,
    band_cells: tuple[float, float] | None = None,
) -> np.ndarray:
    """``(n,)`` which drones, flying straight on at one cell a step from ``start_cells``
    forever, come within ``inflated_radius_cells`` of the obstacle moving at constant velocity
    from ``obstacle_cells`` (closest approach in closed form, over all future time). All of
    them when none is and ``all_if_none``: the threat was raised for the formation, so someone
    has to pass. ``start_cells`` ``(n, 3)`` with ``band_cells``: only drones within the
    obstacle's inflated layers meet it (they fly straight on level)."""
    start = np.asarray(start_cells, dtype=float)
    rel = start[:, :2] - np.asarray(obstacle_cells, dtype=float)
    w = MOVES[FORWARD] - np.asarray(obstacle_vel_cells_per_step, dtype=float)
    ww = float(w @ w)
    t = np.zeros(len(rel)) if ww < 1e-12 else np.maximum(0.0, -(rel @ w) / ww)
    miss = np.linalg.norm(rel + t[:, None] * w, axis=1)
    meets = miss < inflated_radius_cells
    if band_cells is not None and start.shape[1] == 3:
        meets &= (start[:, 2] > band_cells[0]) & (start[:, 2] < band_cells[1])
    return meets if meets.any() or not all_if_none else np.ones(len(rel), dtype=bool)


def nominal_cells(problem: AvoidanceProblem, steps: np.ndarray) -> np.ndarray:
    """``(n, T, dims)``: each drone's formation cell (straight on from its start, at the
    formation's altitude) at ``steps``."""
    k = np.asarray(steps)
    start = formation_start(problem)
    forward = np.zeros((len(k), problem.dims), dtype=k.dtype)
    forward[:, 0] = k
    cells: np.ndarray = start[:, None, :] + forward[None]
    return cells


def formation_start(problem: AvoidanceProblem) -> np.ndarray:
    """``(n, dims)``: the start cells, at the formation's altitude (layer 0) on a 3-D grid."""
    if problem.dims == 2:
        return problem.start_cells
    start = problem.start_cells.copy()
    start[:, 2] = 0
    return start


def done_at(
    problem: AvoidanceProblem,
    pos: np.ndarray,
    steps: np.ndarray,
    elapsed_steps: np.ndarray | None = None,
) -> np.ndarray:
    """Is every drone past every obstacle in its way (and, for each such obstacle it is not
    in the way of, past it too or in its formation cell)? ``pos`` ``(..., n, T, 2)``: cell
    positions at ``steps`` ``(T,)``; returns ``(..., T)``. ``elapsed_steps``: the time then,
    in cruise steps (broadcast against ``(..., n, T)``), when the steps do not all last a
    cruise step; by default ``steps``."""
    done: np.ndarray | None = None
    in_cell = None
    for obstacle, must in problem.to_pass():
        along = pos[..., :2] @ np.asarray(obstacle.pass_direction)  # (..., n, T)
        lines = obstacle.lines()[steps] if elapsed_steps is None else obstacle.lines(elapsed_steps)
        past = along > lines
        if not must.all():
            if in_cell is None:
                in_cell = (pos == nominal_cells(problem, steps)).all(axis=-1)  # (..., n, T)
            past = past | (in_cell & ~must[:, None])
        done = past.all(axis=-2) if done is None else done & past.all(axis=-2)
    if done is None:  # nothing in anyone's way: done as soon as the plan starts
        done = np.ones((*pos.shape[:-3], len(steps)), dtype=bool)
    return done


def cell_size_m(min_separation_m: float, tracking_margin_m: float = 1.0) -> float:
    """Cell edge: √2 (separation + margin), so that two conflict-free rules keep the
    separation even when the vehicles track their waypoints ``tracking_margin_m`` off."""
    return math.sqrt(2.0) * (min_separation_m + tracking_margin_m)


def build_problem(
    *,
    drones_ne_m: np.ndarray,
    obstacles: Sequence[ObstacleEstimate],
    frame: GridFrame,
    min_separation_m: float,
    max_speed_m_s: float,
    max_horizon: int = 60,
    slack_steps: int = 4,
    weights: FitnessWeights | None = None,
    max_accel_m_s2: float = math.inf,
    recoverable_m: float = math.inf,
    vertical: VerticalGrid | None = None,
) -> AvoidanceProblem:
    """Lay the grid for one threat: ``obstacles``, the most urgent first, as estimated at the
    plan's start (swarm frame), each with its track's margin of uncertainty. Positions are
    swarm frame at the plan's start time. ``recoverable_m``: ground the formation can still
    make up after the plan (see :attr:`AvoidanceProblem.recoverable_cells`).

    Every drone has to get past the obstacles in its way; the first obstacle is in someone's
    way even when the grid's rounding leaves it in no one's (the threat was raised for it),
    the others only when they are. The horizon is the longest any of them needs.

    ``vertical``: a 3-D grid, with altitude layers one cell apart (see :class:`VerticalGrid`);
    an obstacle's ``altitude_band_m`` then bounds it in height."""
    start = np.rint(frame.to_cells(drones_ne_m)).astype(np.int64)
    if vertical is not None:
        up = np.asarray(vertical.drones_up_m, dtype=float) / frame.cell_m
        start = np.column_stack([start, np.rint(up).astype(np.int64)])
    spread = int(np.abs(start[:, 1]).max()) if len(start) else 0
    grid_obstacles, needed, half_width = [], 0, spread + 2
    for k, estimate in enumerate(obstacles):
        obs0 = frame.to_cells(np.asarray(estimate.ne_m, dtype=float))
        vel_cells = frame.to_cells(np.add(estimate.ne_m, estimate.vel_ne_m_s)) - obs0  # per s
        vel_steps = vel_cells * frame.step_s  # cells per step
        pass_margin = (estimate.radius_m + min_separation_m) / frame.cell_m
        direction = pass_direction(vel_steps)
        d = np.asarray(direction)
        inflated = (
            estimate.radius_m + min_separation_m + estimate.uncertainty_margin_m
        ) / frame.cell_m
        band = None
        if vertical is not None and estimate.altitude_band_m is not None:
            reach_m = min_separation_m + vertical.margin_m
            bottom_m, top_m = estimate.altitude_band_m
            band = (
                (bottom_m - reach_m - vertical.formation_alt_m) / frame.cell_m,
                (top_m + reach_m - vertical.formation_alt_m) / frame.cell_m,
            )
        # The drones sit on rounded cells: widen by the rounding (up to √2/2 cell) so that a
        # drone the continuous threat assessment sees in the way is in the way here too.
        must_pass = in_the_way(
            start, obs0, vel_steps, inflated + math.sqrt(0.5), all_if_none=k == 0,
            band_cells=band,
        )  # fmt: skip
        if must_pass.any():
            # Steps until the rearmost drone in the way, flying straight on, is past the line.
            closing = float((MOVES[FORWARD] - vel_steps) @ d)
            gap = float(obs0 @ d + pass_margin - (start[must_pass, :2] @ d).min())
            needed = max(
                needed, math.ceil(max(gap, 0.0) / closing) if closing > 1e-6 else max_horizon
            )
        half_width = max(half_width, spread + math.ceil(2.0 * inflated + abs(obs0[1])) + 2)
        grid_obstacles.append((obs0, vel_steps, inflated, pass_margin, direction, must_pass, band))
    horizon = int(min(max_horizon, max(needed + slack_steps, 2)))
    steps = np.arange(horizon + 1)[:, None]
    slow = diagonal_slow_factor(frame.cell_m / frame.step_s, max_speed_m_s)
    layered: dict[str, Any] = {}
    if vertical is not None:
        layered = {
            "layers": vertical.layers(frame.cell_m),
            "move_steps": move_steps_3d(
                frame.cell_m / frame.step_s,
                max_speed_m_s,
                vertical.max_climb_m_s,
                vertical.max_descent_m_s,
            ),
            "climb_energy_per_cell": vertical.climb_energy_per_cell,
        }
    return AvoidanceProblem(
        start_cells=start,
        obstacles=tuple(
            GridObstacle(
                cells=obs0 + steps * vel_steps,
                inflated_radius_cells=inflated,
                pass_margin_cells=pass_margin,
                pass_direction=direction,
                must_pass=must_pass,
                band_cells=band,
            )
            for obs0, vel_steps, inflated, pass_margin, direction, must_pass, band in grid_obstacles
        ),
        horizon=horizon,
        half_width_cells=half_width,
        diagonal_allowed=math.isfinite(slow),
        max_turn_cells=max_accel_m_s2 * frame.step_s**2 / frame.cell_m,
        weights=weights or FitnessWeights(),
        slow_factor=slow if math.isfinite(slow) else 1.0,
        recoverable_cells=recoverable_m / frame.cell_m,
        **layered,
    )


@dataclass(frozen=True)
class Evaluation:
    """Scores of a population of P candidates (each ``(P,)``)."""

    fitness: np.ndarray
    steps: np.ndarray
    """Time: steps to the highest disturbance (horizon + 1 if never reached)."""
    energy: np.ndarray
    deviation: np.ndarray
    conflicts: np.ndarray
    passed: np.ndarray
    tie_break: np.ndarray
    """The clearance tie-breaker's part of ``fitness`` (at most ``FitnessWeights.clearance``)."""
    elapsed_steps: np.ndarray | None = None
    """Time to the highest disturbance in cruise steps (``steps`` but for slow steps)."""
    lost_ground_cells: np.ndarray | None = None
    """Ground the rearmost drone is then behind the formation on the reference (cells, the
    drones matched to the formation's depths front to front; 0 if none is behind)."""

    @property
    def cost(self) -> np.ndarray:
        """``fitness`` without the tie-breaker: the paper's terms and the penalties, the cost
        :func:`flightsw.core.avoidance_exact.solve_exact` minimises."""
        cost: np.ndarray = self.fitness - self.tie_break
        return cost

    def rows(self, index: np.ndarray | slice) -> Evaluation:
        """The scores of the candidates ``index`` (each candidate is scored on its own, so
        these are what scoring those candidates alone gives)."""
        picked: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            picked[f.name] = None if value is None else value[index]
        return Evaluation(**picked)

    def then(self, other: Evaluation) -> Evaluation:
        """These candidates' scores followed by ``other``'s."""
        joined: dict[str, Any] = {}
        for f in fields(self):
            mine, theirs = getattr(self, f.name), getattr(other, f.name)
            joined[f.name] = None if mine is None else np.concatenate([mine, theirs])
        return Evaluation(**joined)


def trajectories(problem: AvoidanceProblem, genes: np.ndarray) -> np.ndarray:
    """Cell positions ``(P, n, H + 1, dims)`` of candidates ``genes`` ``(P, n, H)``."""
    steps = problem.moves[genes]  # (P, n, H, dims)
    pos = np.cumsum(steps, axis=2)
    start = problem.start_cells[None, :, None, :]
    first = np.broadcast_to(start, (*pos.shape[:2], 1, problem.dims))
    return np.concatenate([first, start + pos], axis=2)


def closest_in_step_d2(rel_start: np.ndarray, rel_end: np.ndarray) -> np.ndarray:
    """Squared least distance ``(...)`` during a step between a drone and an obstacle whose
    offsets (drone minus obstacle, ``(..., 2)``) are ``rel_start`` and ``rel_end`` at its
    ends. Both move at constant velocity within a step, so the offset moves on a straight
    line and its closest point is exact; a check at the step's ends and middle alone misses
    a fast obstacle's pass between them (it moves several metres a step)."""
    a = rel_end - rel_start
    aa = a[..., 0] ** 2 + a[..., 1] ** 2
    along = -(rel_start[..., 0] * a[..., 0] + rel_start[..., 1] * a[..., 1])
    tau = np.clip(along / np.where(aa > 0.0, aa, 1.0), 0.0, 1.0)
    cn = rel_start[..., 0] + tau * a[..., 0]
    ce = rel_start[..., 1] + tau * a[..., 1]
    d2: np.ndarray = cn**2 + ce**2
    return d2


def _vertical_gaps(
    z_cells: np.ndarray, band_cells: tuple[float, float]
) -> tuple[np.ndarray, np.ndarray]:
    """How far (cells) drones at layers ``z_cells`` ``(..., T)`` are above or below an
    obstacle's inflated ``band_cells``, at each step ``(..., T)`` and, least over either
    end, during each step ``(..., T - 1)`` (a drone moves straight between layers); 0 within."""
    low, high = band_cells
    gap = np.maximum(0.0, np.maximum(low - z_cells, z_cells - high))
    z0, z1 = z_cells[..., :-1], z_cells[..., 1:]
    during = np.maximum(
        0.0, np.maximum(low - np.maximum(z0, z1), np.minimum(z0, z1) - high)
    )  # fmt: skip
    return gap, during


def _cylinder_clearance(d2_cells: np.ndarray, gap_cells: np.ndarray, r_cells: float) -> np.ndarray:
    """Distance (cells) to an inflated obstacle of radius ``r_cells`` from points whose
    squared distance over the ground from its axis is ``d2_cells`` and whose vertical gap to
    its band is ``gap_cells`` (negative: inside over the ground, within the band)."""
    over_ground = np.sqrt(d2_cells) - r_cells
    clearance: np.ndarray = np.where(
        gap_cells > 0.0, np.hypot(np.maximum(over_ground, 0.0), gap_cells), over_ground
    )
    return clearance


def _duplicates(keys: np.ndarray) -> np.ndarray:
    """Count, along axis 1, entries equal to another entry: ``keys`` ``(P, n, T)``."""
    s = np.sort(keys, axis=1)
    equal = s[:, 1:, :] == s[:, :-1, :]
    count: np.ndarray = equal.sum(axis=1)  # (P, T)
    return count


def _into_vacated(cell_key: np.ndarray, genes: np.ndarray) -> np.ndarray:
    """Per candidate and move ``(P, H)``: drones entering a cell another drone leaves in that
    step along a different direction (following it straight is fine).

    Each drone contributes its start cell and its end cell, packed with a start/end flag and
    its move into one integer; after one sort, a start and an end of the same cell sit side
    by side, and differing moves mark the conflict. (A drone that stays has the same move in
    both entries, so it never matches itself.)"""
    start, end = cell_key[:, :, :-1], cell_key[:, :, 1:]  # (P, n, H)
    codes = np.concatenate([(start * 2) * 9 + genes, (end * 2 + 1) * 9 + genes], axis=1)
    codes.sort(axis=1)
    cell = codes // 18
    flag = (codes // 9) % 2
    move = codes % 9
    hit = (cell[:, 1:] == cell[:, :-1]) & (flag[:, 1:] != flag[:, :-1])
    hit &= move[:, 1:] != move[:, :-1]
    count: np.ndarray = hit.sum(axis=1)
    return count


def evaluate(problem: AvoidanceProblem, genes: np.ndarray) -> Evaluation:
    """Score candidates ``genes`` ``(P, n, H)`` of move indices, all at once."""
    P = genes.shape[0]
    H = problem.horizon
    w = problem.weights
    pos = trajectories(problem, genes)  # (P, n, H+1, dims)
    level = pos[..., :2] if problem.dims == 3 else pos  # over the ground
    slow = problem.has_slow_steps
    durations = step_durations(problem, genes) if slow else np.ones((P, H))  # (P, H)
    elapsed = np.concatenate([np.zeros((P, 1)), np.cumsum(durations, axis=1)], axis=1)

    # Highest disturbance: first step at which every drone is done with the obstacles.
    past = done_at(problem, pos, np.arange(H + 1), elapsed[:, None, :] if slow else None)
    passed = cast(np.ndarray, past.any(axis=1))  # (P,): ``past`` is 2-D
    K = np.where(passed, past.argmax(axis=1), H)  # (P,)
    active_steps = np.arange(H + 1)[None, :] <= K[:, None]  # (P, H+1) steps that count
    active_moves = active_steps[:, 1:]  # move k leads into step k+1
    elapsed_k = elapsed[np.arange(P), K]  # (P,) cruise steps

    energy = (problem.move_energy[genes] * active_moves[:, None, :]).sum(axis=(1, 2))
    forward_k = np.zeros((P, problem.dims), dtype=K.dtype)
    forward_k[:, 0] = K
    nominal = formation_start(problem)[None, :, :] + forward_k[:, None, :]
    at_k = pos[np.arange(P), :, K, :]  # (P, n, dims)
    deviation = np.linalg.norm(at_k - nominal, axis=2).sum(axis=1)
    # Behind the formation on the reference (one cell a cruise step from the start cells),
    # the drones matched to its depths front to front: the least ground the rearmost one can
    # be behind a slot, for the depths of the slots (the bottleneck matching on a line).
    depths = np.sort(problem.start_cells[:, 0])[::-1].astype(float)  # (n,)
    front_first = -np.sort(-at_k[..., 0], axis=1)  # (P, n)
    lost = np.maximum(0.0, (elapsed_k[:, None] + depths[None, :] - front_first).max(axis=1))

    # Conflicts, counted over the steps that count.
    conflicts = np.zeros(P, dtype=np.int64)
    room: np.ndarray | None = None  # (P, n) closest clearance to any obstacle, capped
    for obstacle in problem.obstacles:
        # The obstacle at each step's time: the same for every candidate unless steps slow.
        obs = obstacle.at(elapsed) if slow else obstacle.cells[None]  # (P|1, H+1, 2)
        r2 = obstacle.inflated_radius_cells**2
        rel = level - obs[:, None, :, :]
        d2_obs = rel[..., 0] ** 2 + rel[..., 1] ** 2  # (P, n, H+1)
        d2_during = closest_in_step_d2(rel[:, :, :-1, :], rel[:, :, 1:, :])  # (P, n, H)
        if obstacle.band_cells is None or problem.dims == 2:
            conflicts += ((d2_obs < r2) & active_steps[:, None, :]).sum(axis=(1, 2))
            conflicts += ((d2_during < r2) & active_moves[:, None, :]).sum(axis=(1, 2))
            closest2 = np.minimum(
                np.where(active_steps[:, None, :], d2_obs, np.inf).min(axis=2),
                np.where(active_moves[:, None, :], d2_during, np.inf).min(axis=2),
            )  # (P, n)
            clear = np.clip(
                np.sqrt(closest2) - obstacle.inflated_radius_cells, 0.0, w.clearance_cap_cells
            )
        else:
            gap_obs, gap_during = _vertical_gaps(pos[..., 2], obstacle.band_cells)
            inside = (d2_obs < r2) & (gap_obs == 0.0)
            inside_during = (d2_during < r2) & (gap_during == 0.0)
            conflicts += (inside & active_steps[:, None, :]).sum(axis=(1, 2))
            conflicts += (inside_during & active_moves[:, None, :]).sum(axis=(1, 2))
            r = obstacle.inflated_radius_cells
            room_obs = _cylinder_clearance(d2_obs, gap_obs, r)
            room_during = _cylinder_clearance(d2_during, gap_during, r)
            closest = np.minimum(
                np.where(active_steps[:, None, :], room_obs, np.inf).min(axis=2),
                np.where(active_moves[:, None, :], room_during, np.inf).min(axis=2),
            )  # (P, n)
            clear = np.clip(closest, 0.0, w.clearance_cap_cells)
        room = clear if room is None else np.minimum(room, clear)
    assert room is not None  # a problem has an obstacle
    cramped = (1.0 - room / w.clearance_cap_cells).mean(axis=1)  # (P,) in [0, 1]
    if problem.n > 1:
        # Between drones, over the ground: on a 3-D grid too no two share a column, so the
        # separations the level grid guarantees (see the module's notes) hold at any layers.
        level_genes = genes if problem.dims == 2 else problem.horizontal_moves[genes]
        big = 4 * (problem.half_width_cells + 2 * H + 8)
        cell_key = level[..., 0] * big + level[..., 1]  # (P, n, H+1)
        conflicts += (_duplicates(cell_key) * active_steps).sum(axis=1)
        twice_mid = level[:, :, 1:, :] + level[:, :, :-1, :]  # midpoints, in half cells
        mid_key = twice_mid[..., 0] * (2 * big) + twice_mid[..., 1]
        moving = level_genes != STAY
        # A stationary drone's "midpoint" is its cell, already covered above.
        mid_key = np.where(moving, mid_key, -np.arange(problem.n)[None, :, None] - 1 - 10**12)
        conflicts += (_duplicates(mid_key) * active_moves).sum(axis=1)
        conflicts += (_into_vacated(cell_key, level_genes) * active_moves).sum(axis=1)
    outside = np.abs(pos[..., 1]) > problem.half_width_cells
    if problem.dims == 3:
        low, high = problem.layers
        outside |= (pos[..., 2] < low) | (pos[..., 2] > high)
    conflicts += (outside & active_steps[:, None, :]).sum(axis=(1, 2))
    if problem.forbidden_moves.any():
        conflicts += (problem.forbidden_moves[genes] & active_moves[:, None, :]).sum(axis=(1, 2))
    if math.isfinite(problem.max_turn_cells):
        before = np.concatenate([np.full_like(genes[:, :, :1], FORWARD), genes[:, :, :-1]], 2)
        if slow:
            sharp = _sharp_turns(problem, before, genes, durations)
        else:
            sharp = problem.turn2[before, genes] > problem.max_turn_cells**2 + 1e-9
        conflicts += (sharp & active_moves[:, None, :]).sum(axis=(1, 2))

    fitness = (
        w.time * elapsed_k
        + w.energy * energy
        + w.deviation * deviation
        + w.conflict * conflicts
        + w.not_passed * (~passed)
        + w.clearance * cramped
        + w.lost_ground * np.maximum(0.0, lost - problem.recoverable_cells)
    )
    return Evaluation(
        fitness.astype(float),
        K,
        energy,
        deviation,
        conflicts,
        passed,
        w.clearance * cramped,
        elapsed_k,
        lost,
    )


def _sharp_turns(
    problem: AvoidanceProblem, before: np.ndarray, genes: np.ndarray, durations: np.ndarray
) -> np.ndarray:
    """``(P, n, H)``: move k turns sharper than the acceleration allows, the steps lasting
    ``durations`` ``(P, H)`` cruise steps (the first move counted from cruise): the change of
    velocity within the shorter of the two steps."""
    d_before = np.concatenate([np.ones_like(durations[:, :1]), durations[:, :-1]], axis=1)
    v_before = problem.moves[before] / d_before[:, None, :, None]
    v_now = problem.moves[genes] / durations[:, None, :, None]
    change2 = ((v_now - v_before) ** 2).sum(axis=-1)
    limit = problem.max_turn_cells * np.minimum(durations, d_before)[:, None, :]
    sharp: np.ndarray = change2 > limit**2 + 1e-9
    return sharp


def side_moves(diagonal_allowed: bool) -> tuple[int, int]:
    """The moves that shift a drone one lane (right, left): diagonal ones keep its forward
    progress (in a slow step when the vehicles have less than √2 × cruise, the swarm slowing
    down with it); when the vehicles cannot fly a diagonal step at all, sideways ones (the
    drone falls back a cell, as the paper's leader slows down while it deviates)."""
    return (FORWARD_RIGHT, FORWARD_LEFT) if diagonal_allowed else (RIGHT, LEFT)


def lane_moves(problem: AvoidanceProblem) -> tuple[int, ...]:
    """Every move that shifts a drone one lane: :func:`side_moves`, and the sideways ones too
    when a diagonal slows the swarm down (one drone dropping a cell back may then cost less)."""
    moves: tuple[int, ...] = side_moves(problem.diagonal_allowed)
    if problem.diagonal_allowed and problem.slow_factor != 1.0:
        moves = (*moves, RIGHT, LEFT)
    return moves


def seed_rules(problem: AvoidanceProblem, max_shift: int | None = None) -> np.ndarray:
    """The seeded candidates: straight on, and every shift left / right by k cells (made by
    :func:`side_moves` at the start) then straight on — for the whole swarm, for only the
    drones whose straight path meets an obstacle, and parting the swarm around the most
    urgent one; on a 3-D grid, every climb and descent by k layers too. ``(S, n, H)``."""
    n, H = problem.n, problem.horizon
    right, left = side_moves(problem.diagonal_allowed)
    max_shift = max_shift or min(H, math.ceil(2 * problem.max_inflated_radius_cells) + 2)
    straight = np.full((n, H), FORWARD, dtype=np.int64)
    blocked = _blocked_straight(problem)
    # Part the swarm around the obstacle: those on its left go left, the others right.
    left_of = problem.start_cells[:, 1] < problem.primary.cells[0, 1]
    rules = [straight, *_least_shift_rules(problem, blocked, left_of, max_shift)]
    for k in range(1, max_shift + 1):
        for move in (right, left):
            all_shift = straight.copy()
            all_shift[:, :k] = move
            rules.append(all_shift)
            if blocked.any() and not blocked.all():
                some = straight.copy()
                some[blocked, :k] = move
                rules.append(some)
        parted = straight.copy()
        parted[left_of, :k] = left
        parted[~left_of, :k] = right
        rules.append(parted)
    if problem.dims == 3:
        # Over or under: the whole swarm, or only the drones in the way, k layers at once.
        for move, reach in ((CLIMB, problem.layers[1]), (DESCEND, -problem.layers[0])):
            for k in range(1, min(reach, H) + 1):
                for who in (np.ones(n, dtype=bool), blocked):
                    if who.any():
                        rule = straight.copy()
                        rule[who, :k] = move
                        rules.append(rule)
    return np.stack(rules)


def _least_shifts(problem: AvoidanceProblem, blocked: np.ndarray, max_shift: int) -> np.ndarray:
    """``(n, 2)``: per drone, the fewest lanes a shift to the right / left at the start
    (:func:`side_moves`, then straight on) must take it to clear every obstacle, alone;
    0 for a drone not ``blocked`` on the straight path, ``max_shift + 1`` where no shift up
    to ``max_shift`` does."""
    n, H = problem.n, problem.horizon
    K = min(max_shift, H)
    genes = np.full((K, 2, n, H), FORWARD, dtype=np.int64)  # shift k + 1 to either side
    for k in range(K):
        for side, move in enumerate(side_moves(problem.diagonal_allowed)):
            genes[k, side, :, : k + 1] = move
    clear = ~_meets_obstacle(problem, genes.reshape(2 * K, n, H)).reshape(K, 2, n)
    least = np.where(clear.any(axis=0), clear.argmax(axis=0) + 1, max_shift + 1).T
    least[~blocked] = 0
    return least


def _least_shift_rules(
    problem: AvoidanceProblem, blocked: np.ndarray, left_of: np.ndarray, max_shift: int
) -> list[np.ndarray]:
    """Candidates in which only the drones ``blocked`` on the straight path move, each by the
    fewest lanes that clear every obstacle for it alone (:func:`_least_shifts`; ``(n, H)``
    rules: to its nearer clear side, the swarm's parting side on a tie; all to the right;
    all to the left). Where every drone shifts alike, the seeds above cover it; a swarm
    whose drones need different shifts is otherwise a long search (each drone's rule
    comes whole from one seed or another)."""
    n, H = problem.n, problem.horizon
    if not blocked.any():
        return []
    least = _least_shifts(problem, blocked, max_shift)
    sides = side_moves(problem.diagonal_allowed)
    rules = []
    nearer = np.where(least[:, 0] == least[:, 1], left_of, least[:, 1] < least[:, 0])
    for side_of in (nearer, np.zeros(n, dtype=bool), np.ones(n, dtype=bool)):
        rule = np.full((n, H), FORWARD, dtype=np.int64)
        for d in np.flatnonzero(blocked):
            side = int(side_of[d])
            rule[d, : min(int(least[d, side]), max_shift, H)] = sides[side]
        rules.append(rule)
    return rules


def _blocked_straight(problem: AvoidanceProblem) -> np.ndarray:
    """``(n,)`` which drones flying straight on would meet an inflated obstacle."""
    genes = np.full((1, problem.n, problem.horizon), FORWARD, dtype=np.int64)
    blocked: np.ndarray = _meets_obstacle(problem, genes)[0]
    return blocked


def _meets_obstacle(problem: AvoidanceProblem, genes: np.ndarray) -> np.ndarray:
    """``(P, n)``: which drones of candidates ``genes`` ``(P, n, H)`` come inside an inflated
    obstacle at some step, whichever obstacle, over the whole horizon."""
    pos = trajectories(problem, genes)  # (P, n, H+1, dims)
    meets = np.zeros(genes.shape[:2], dtype=bool)
    for obstacle in problem.obstacles:
        d = np.linalg.norm(pos[..., :2] - obstacle.cells[None, None], axis=3)
        inside = d < obstacle.inflated_radius_cells
        if obstacle.band_cells is not None and problem.dims == 3:
            inside &= _vertical_gaps(pos[..., 2], obstacle.band_cells)[0] == 0.0
        meets |= inside.any(axis=2)
    return meets


def waypoints_cells(problem: AvoidanceProblem, rule: np.ndarray, steps: int) -> np.ndarray:
    """Cell positions ``(n, steps + 1, 2)`` of one candidate ``rule`` ``(n, H)``."""
    return trajectories(problem, rule[None])[0, :, : steps + 1, :]
