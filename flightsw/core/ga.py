"""The genetic algorithm that finds each drone's rule in the avoidance grid.

A candidate is a rule (move sequence) per drone, ``(n, H)`` move indices. The population
starts from random rules, the seeded ones (straight on; shifts left / right; each blocked
drone's fewest-lane shift) and one built drone by drone from the best seed
(:func:`_drone_by_drone`). Each generation: elitism keeps the best few; the rest are
children of tournament-selected parents, recombined drone by drone (a child takes each
drone's whole rule from one parent, or joins its parents' rules at a step where the moves
may follow each other) and mutated (a move replaced by one the vehicles can fly between its
neighbours, and a drone's rule reset to a shifted-then-straight one, which keeps good
structure). Whole populations are evaluated at once (:func:`evaluate`).

The budget is a number of generations, with an early stop when the best score has not
improved for ``patience`` generations; a caller that also wants a wall-time budget passes
``keep_going(generation) -> bool`` (the agent runtime does, with its clock; the fast
simulator does not, so its runs are deterministic). Same problem, parameters and seed: the
same plan.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from flightsw.core.avoidance import (
    CLIMB,
    DESCEND,
    FORWARD,
    MOVES,
    AvoidanceProblem,
    Evaluation,
    evaluate,
    lane_moves,
    seed_rules,
    side_moves,
)


@dataclass(frozen=True)
class GAParams:
    population: int = 40
    generations: int = 40
    patience: int = 7
    """Generations without a better candidate before the search stops (one that still has
    conflicts is rescued instead)."""
    patience_many: int = 4
    """The same from :attr:`many_drones` drones: a generation there costs 4 to 8 times one
    of 8 drones, and the seeds (the drone-by-drone one) give the plan. Over 10 encounters
    each of 12 and 16 drones (5 seeds) 4 found every plan 7 found; at 8 drones it lost
    (mean gap 2.1 % to 3.1 %)."""
    many_drones: int = 12
    elite: int = 4
    tournament: int = 3
    gene_mutation: float = 0.02
    """Probability of each move being replaced by a random one."""
    rule_reset: float = 0.05
    """Probability of a drone's rule being replaced by a shift-then-straight one."""
    drone_by_drone_passes: int = 2
    """Passes of the drone-by-drone seed (:func:`_drone_by_drone`); 0: none."""
    drone_by_drone_visits: int = 32
    """At most this many drones visited (each scores about a third of a generation): two
    passes over 16 drones, one over 32."""
    cut_crossover: float = 0.3
    """Probability of a child's drone rule joining its parents' at a step (the rest take a
    drone's whole rule from one parent)."""
    rescue_generations: int = 120
    """Generations beyond ``generations`` while the best candidate still has conflicts."""
    climb_steps: int = 8
    """Single-change improvements tried from a stalled best candidate that has conflicts."""
    climb_genes: int = 2_000_000
    """At most this many moves (candidates × drones × steps) evaluated per climbing step. A
    larger neighbourhood (16 drones and more; 8 drones stay below it) is sampled, and its
    climb stops once the candidate is conflict-free: one step then costs about as much as
    a few dozen generations, and the climb does not polish a large swarm's plan for
    seconds."""


@dataclass(frozen=True)
class GAResult:
    rule: np.ndarray
    """Best candidate, ``(n, H)`` move indices."""
    evaluation: Evaluation
    """Its scores (arrays of length 1)."""
    best_fitness: list[float]
    """Best fitness after each generation (index 0: the initial population)."""
    generations: int


def _random_rules(
    rng: np.random.Generator, count: int, n: int, horizon: int, moves: int = len(MOVES)
) -> np.ndarray:
    # Mostly straight on, as good rules are: a uniform draw over 9 moves is nearly all noise.
    genes = np.full((count, n, horizon), FORWARD, dtype=np.int64)
    noisy = rng.random((count, n, horizon)) < 0.3
    genes[noisy] = rng.integers(0, moves, int(noisy.sum()))
    return genes


def _follows(problem: AvoidanceProblem) -> np.ndarray:
    """``(M, M)``: whether move b may follow move a, a cruise step each: within the turn
    limit, and not diagonal where the vehicles cannot fly a diagonal step. The GA draws its
    variations from these (:func:`evaluate` still judges every candidate, slow steps
    included); a uniform draw over the nine moves is mostly a turn no vehicle can fly."""
    M = len(problem.moves)
    follows = np.ones((M, M), dtype=bool)
    if math.isfinite(problem.max_turn_cells):
        follows &= problem.max_turn_cells**2 + 1e-9 >= problem.turn2
    follows[:, problem.forbidden_moves] = False
    return follows


def _mutate(
    rng: np.random.Generator, children: np.ndarray, where: np.ndarray, follows: np.ndarray
) -> None:
    """Replace the moves ``where`` ``(P, n, H)`` in place, each by another drawn uniformly
    from those that may follow the move before it (straight on before the first) and be
    followed by the move after it; a move with no such other stays."""
    c, d, k = np.nonzero(where)
    if len(c) == 0:
        return
    H = children.shape[2]
    before = np.where(k > 0, children[c, d, np.maximum(k - 1, 0)], FORWARD)
    after = children[c, d, np.minimum(k + 1, H - 1)]
    allowed = follows[before] & (follows[:, after].T | (k == H - 1)[:, None])
    allowed[np.arange(len(c)), children[c, d, k]] = False
    keys = rng.random(allowed.shape) * allowed
    has = allowed.any(axis=1)
    children[c[has], d[has], k[has]] = keys.argmax(axis=1)[has]


def _crossover(
    rng: np.random.Generator,
    mother: np.ndarray,
    father: np.ndarray,
    follows: np.ndarray,
    cut: float,
) -> np.ndarray:
    """Children ``(P, n, H)`` taking each drone's whole rule from one parent, or, with
    probability ``cut``, the mother's moves up to a step and the father's from it: a step
    drawn where the father's move may follow the mother's (one manoeuvre's start with the
    other's end)."""
    count, n, H = mother.shape
    take_father = rng.random((count, n, 1)) < 0.5
    children = np.where(take_father, father, mother)
    if H < 2 or cut <= 0.0:
        return children
    joins = follows[mother[..., :-1], father[..., 1:]]  # (P, n, H-1): cut before step k+1
    keys = rng.random(joins.shape) * joins
    at = keys.argmax(axis=2) + 1  # (P, n)
    spliced = rng.random((count, n)) < cut
    spliced &= joins.any(axis=2)
    later = np.arange(H)[None, None, :] >= at[..., None]
    joined = np.where(later, father, mother)
    return np.where(spliced[..., None], joined, children)


def _drone_by_drone(
    problem: AvoidanceProblem,
    start: np.ndarray,
    bank: np.ndarray,
    params: GAParams,
    keep_going: Callable[[int], bool] | None = None,
) -> np.ndarray:
    """A candidate built drone by drone from ``start`` (the best seed): each drone in turn,
    front to back, takes the rule among straight on and the shifts that begin at once (from
    ``bank``) that makes the whole candidate best, the others kept; again while another
    drone's rule changed since, at most :attr:`GAParams.drone_by_drone_passes` times over.
    It finds plans in which drones shift by different amounts, each as little as it
    needs, which recombining whole seeded rules reaches only by chance. ``keep_going(0)``
    is asked before each drone (the caller's wall budget)."""
    rule: np.ndarray = start.copy()
    options = bank[bank[:, 0] != FORWARD]
    options = np.concatenate([np.full((1, problem.horizon), FORWARD), options])
    order = np.argsort(-problem.start_cells[:, 0], kind="stable")
    involved = (rule != FORWARD).any(axis=1)
    for ob in problem.obstacles:
        involved |= ob.must_pass_mask(problem.n)
    order = order[involved[order]]
    changes = 0  # rules changed so far; a drone needs a visit after a change it has not seen
    seen = np.full(problem.n, -1)
    visits = 0
    for d in np.tile(order, params.drone_by_drone_passes):
        if seen[d] == changes:
            continue
        if visits == params.drone_by_drone_visits or (keep_going is not None and not keep_going(0)):
            break
        visits += 1
        trial = np.repeat(rule[None], len(options), axis=0)
        trial[:, d] = options
        best = trial[int(np.argmin(evaluate(problem, trial).fitness))]
        if (best != rule).any():
            rule, changes = best, changes + 1
        seen[d] = changes
    return rule


def _shift_bank(
    horizon: int, max_shift: int, diagonal_allowed: bool, moves: tuple[int, ...] | None = None
) -> np.ndarray:
    """Every single-drone rule "straight, shift k cells to one side, straight", ``(B, H)``,
    shifting by ``moves`` (by default :func:`side_moves`)."""
    bank = []
    for k in range(max_shift + 1):
        for start in range(max(1, horizon - k)):
            for move in moves or side_moves(diagonal_allowed):
                rule = np.full(horizon, FORWARD, dtype=np.int64)
                rule[start : start + k] = move
                bank.append(rule)
    return np.stack(bank)


def _layer_bank(horizon: int, layers: tuple[int, int]) -> np.ndarray:
    """Every single-drone rule "straight, climb (or descend) k layers, straight" within
    ``layers``, ``(B, H)``, on a 3-D grid: the vertical counterpart of :func:`_shift_bank`."""
    bank = []
    for move, reach in ((CLIMB, layers[1]), (DESCEND, -layers[0])):
        for k in range(1, reach + 1):
            for start in range(max(1, horizon - k)):
                rule = np.full(horizon, FORWARD, dtype=np.int64)
                rule[start : start + k] = move
                bank.append(rule)
    return np.stack(bank) if bank else np.empty((0, horizon), dtype=np.int64)


def _neighbourhood_moves(rule: np.ndarray, bank: np.ndarray, M: int = len(MOVES)) -> int:
    """Moves (candidates × drones × steps) in :func:`_neighbours` of ``rule``."""
    n, H = rule.shape
    return int((n * H * M + n * len(bank)) * n * H)


def _neighbours(
    rule: np.ndarray,
    bank: np.ndarray,
    sample: tuple[np.random.Generator, int] | None = None,
    M: int = len(MOVES),
) -> np.ndarray:
    """Every candidate that differs from ``rule`` ``(n, H)`` in one of the ``M`` moves, or
    in one drone's rule taken from ``bank`` ``(B, H)``; with ``sample = (rng, count)``,
    ``count`` of them drawn with ``rng``."""
    n, H = rule.shape
    single, banked_count = n * H * M, n * len(bank)
    if sample is not None:
        rng, count = sample
        pick = np.sort(rng.choice(single + banked_count, size=count, replace=False))
        near = np.repeat(rule[None], len(pick), axis=0)
        one = pick[pick < single]
        d, k, m = np.unravel_index(one, (n, H, M))
        near[np.arange(len(one)), d, k] = m
        drone, b = np.divmod(pick[pick >= single] - single, len(bank))
        near[len(one) + np.arange(len(drone)), drone] = bank[b]
    else:
        moves = np.repeat(rule[None], single, axis=0).reshape(n, H, M, n, H)
        d, k, m = np.meshgrid(np.arange(n), np.arange(H), np.arange(M), indexing="ij")
        moves[d, k, m, d, k] = m
        banked = np.repeat(rule[None], banked_count, axis=0).reshape(n, len(bank), n, H)
        for drone in range(n):
            banked[drone, :, drone, :] = bank
        near = np.concatenate([moves.reshape(-1, n, H), banked.reshape(-1, n, H)])
    changed: np.ndarray = near[(near != rule[None]).any(axis=(1, 2))]
    return changed


def _rescue(
    problem: AvoidanceProblem,
    params: GAParams,
    rng: np.random.Generator,
    pop: np.ndarray,
    ev: Evaluation,
    bank: np.ndarray,
    keep_going: Callable[[], bool] | None = None,
) -> tuple[np.ndarray, Evaluation]:
    """The population after a stall on a best candidate that has conflicts: that candidate
    improved by single changes (:func:`_neighbours`) while they improve it (and
    ``keep_going()`` allows), in place of the worst; or, when none does, the elite kept and
    the rest drawn afresh."""
    i = int(np.argmin(ev.fitness))
    rule, fit = pop[i], float(ev.fitness[i])
    n, H = rule.shape
    M = len(problem.moves)
    sampled = _neighbourhood_moves(rule, bank, M) > params.climb_genes
    sample = (rng, max(1, params.climb_genes // (n * H))) if sampled else None
    for _ in range(params.climb_steps):
        if keep_going is not None and not keep_going():
            break
        near = _neighbours(rule, bank, sample, M)
        near_ev = evaluate(problem, near)
        j = int(np.argmin(near_ev.fitness))
        if near_ev.fitness[j] >= fit - 1e-9:
            break
        rule, fit = near[j], float(near_ev.fitness[j])
        if sampled and near_ev.conflicts[j] == 0:
            break
    P = len(pop)
    if fit < float(ev.fitness[i]) - 1e-9:
        pop = pop.copy()
        pop[int(np.argmax(ev.fitness))] = rule
    else:
        keep = pop[np.argsort(ev.fitness, kind="stable")[: params.elite]]
        fresh = _random_rules(rng, P - params.elite, n, H, M)
        pick = rng.random((P - params.elite, n)) < 0.5
        fresh[pick] = bank[rng.integers(0, len(bank), int(pick.sum()))]
        pop = np.concatenate([keep, fresh])
    return pop, evaluate(problem, pop)


def evolve(
    problem: AvoidanceProblem,
    params: GAParams,
    seed: int,
    keep_going: Callable[[int], bool] | None = None,
) -> GAResult:
    rng = np.random.default_rng(seed)
    n, H, P = problem.n, problem.horizon, params.population
    patience = params.patience_many if n >= params.many_drones else params.patience
    max_shift = max(2, int(np.ceil(2 * problem.max_inflated_radius_cells)) + 2)
    bank = _shift_bank(H, max_shift, problem.diagonal_allowed, lane_moves(problem))
    if problem.dims == 3:
        bank = np.concatenate([bank, _layer_bank(H, problem.layers)])
    M = len(problem.moves)
    follows = _follows(problem)
    seeds = seed_rules(problem)[:P]
    if params.drone_by_drone_passes > 0 and len(seeds) < P:
        # In a free place after the seeds. Where they fill the population (a wide obstacle:
        # many shifts) it was no better in front of them (10 encounters of 16 drones, the
        # same plans) and costs a pass over the drones.
        seeded = evaluate(problem, seeds)
        best = seeds[int(np.argmin(seeded.fitness))]
        rest = np.concatenate([
            _drone_by_drone(problem, best, bank, params, keep_going)[None],
            _random_rules(rng, P - len(seeds) - 1, n, H, M),
        ])  # fmt: skip
        pop = np.concatenate([seeds, rest])
        ev = seeded.then(evaluate(problem, rest))
    else:
        pop = np.concatenate([seeds, _random_rules(rng, P - len(seeds), n, H, M)])
        ev = evaluate(problem, pop)
    history = [float(ev.fitness.min())]
    stale = 0
    gen = 0
    for gen in range(1, params.generations + params.rescue_generations + 1):
        if keep_going is not None and not keep_going(gen):
            gen -= 1
            break
        order = np.argsort(ev.fitness, kind="stable")
        elite = pop[order[: params.elite]]
        count = P - params.elite
        # Tournament selection of two parents per child.
        contenders = rng.integers(0, P, (2, count, params.tournament))
        winners = contenders[
            np.arange(2)[:, None], np.arange(count)[None, :],
            ev.fitness[contenders].argmin(axis=2),
        ]  # fmt: skip
        mother, father = pop[winners[0]], pop[winners[1]]
        children = _crossover(rng, mother, father, follows, params.cut_crossover)
        _mutate(rng, children, rng.random(children.shape) < params.gene_mutation, follows)
        reset = rng.random((count, n)) < params.rule_reset
        children[reset] = bank[rng.integers(0, len(bank), int(reset.sum()))]
        pop = np.concatenate([elite, children])
        ev = ev.rows(order[: params.elite]).then(evaluate(problem, children))
        best = float(ev.fitness.min())
        stale = stale + 1 if best >= history[-1] - 1e-9 else 0
        history.append(best)
        if stale < patience and gen < params.generations:
            continue
        i = int(np.argmin(ev.fitness))
        if ev.conflicts[i] == 0:
            break
        if stale >= patience:
            # Stalled on a plan with conflicts: climb from it; with nothing better near it,
            # keep the elite and draw the rest afresh.
            more = None if keep_going is None else (lambda g=gen: keep_going(g))
            pop, ev = _rescue(problem, params, rng, pop, ev, bank, more)
            stale = 0
    i = int(np.argmin(ev.fitness))
    one = evaluate(problem, pop[i : i + 1])
    return GAResult(pop[i].copy(), one, history, gen)
