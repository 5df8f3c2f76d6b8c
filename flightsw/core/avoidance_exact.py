"""Exact solution of small avoidance-grid problems, the reference the GA is measured against.

Dynamic programming over the joint cell positions of all drones, step by step: a joint state
is kept only with its cheapest energy so far, expanded by every joint move that makes no
conflict, and closed when every drone has passed the obstacle's line, or is out of its way
and in its formation cell (the highest disturbance; the time is then fixed and the deviation
known). Branch and bound prunes states whose lower bound (the energy spent so far and the time
every drone in the obstacle's way still needs to pass, advancing as fast as a move can)
cannot beat the best closed state or a given upper bound.

Exponential in the number of drones (9^n joint moves): meant for 2-3 drones and short
horizons. The cost is the GA's fitness without penalties, so the two are comparable. With
slow steps (:attr:`~flightsw.core.avoidance.AvoidanceProblem.slow_factor`) a state also
carries the time elapsed, on which the obstacle's position depends.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from flightsw.core.avoidance import (
    DIAGONAL,
    FORWARD,
    MOVE_ENERGY,
    MOVES,
    STAY,
    TURN2,
    AvoidanceProblem,
    GridObstacle,
    closest_in_step_d2,
    done_at,
)


@dataclass(frozen=True)
class ExactResult:
    fitness: float
    steps: int
    energy: int
    deviation: float
    rule: np.ndarray | None
    """``(n, K)`` move indices of an optimal rule (None when nothing is feasible)."""
    states_expanded: int


def solve_exact(problem: AvoidanceProblem, upper_bound: float = math.inf) -> ExactResult:
    n, H, w = problem.n, problem.horizon, problem.weights
    joint = np.array(list(itertools.product(range(len(MOVES)), repeat=n)), dtype=np.int64)
    if not problem.diagonal_allowed:
        joint = joint[~DIAGONAL[joint].any(axis=1)]
    jm = MOVES[joint]  # (J, n, 2)
    je = MOVE_ENERGY[joint].sum(axis=1)  # (J,)
    slow = problem.slow_factor != 1.0
    jd = np.where(DIAGONAL[joint].any(axis=1), problem.slow_factor, 1.0)  # (J,) step lengths
    to_pass = problem.to_pass()
    depths = np.sort(problem.start_cells[:, 0])[::-1].astype(float)
    allowed_moves = MOVES[~DIAGONAL | problem.diagonal_allowed]
    start = problem.start_cells.astype(np.int64)

    turn_limit2 = problem.max_turn_cells**2 + 1e-9
    created = start[None]  # (S, n, 2) joint states of this step, as created
    created_last = np.full((1, n), FORWARD, dtype=np.int64)  # each drone's last move
    created_e = np.zeros(1, dtype=np.int64)
    created_s = np.zeros(1)  # cruise steps elapsed
    history: list[tuple[np.ndarray, np.ndarray]] = []  # per step: (parent, joint move)
    best = ExactResult(math.inf, -1, -1, math.inf, None, 0)
    best_cost, best_at = upper_bound, None
    expanded = 0
    for k in range(H + 1):
        elapsed_now = created_s[:, None, None] if slow else None
        passed = done_at(problem, created[:, :, None, :], np.array([k]), elapsed_now)[:, 0]
        if passed.any():
            idx = np.flatnonzero(passed)
            nominal = start + np.array([k, 0])
            dev = np.linalg.norm(created[idx] - nominal[None], axis=2).sum(axis=1)
            front_first = -np.sort(-created[idx][..., 0], axis=1)
            lost = np.maximum(
                0.0, (created_s[idx, None] + depths[None, :] - front_first).max(axis=1)
            )
            cost = (
                w.time * created_s[idx] + w.energy * created_e[idx] + w.deviation * dev
                + w.lost_ground * np.maximum(0.0, lost - problem.recoverable_cells)
            )  # fmt: skip
            i = int(np.argmin(cost))
            if cost[i] < best_cost:
                best_cost = float(cost[i])
                best_at = (k, int(idx[i]), int(created_e[idx[i]]), float(dev[i]))
        if k == H:
            break
        # Lower bound on what an open state still costs. Time: for each obstacle, advancing
        # along its pass direction as fast as a move can, the first step at which every
        # drone in its way is past its (moving) line; the latest of these. (The others may
        # be done in their cells at any step.) Energy: what is spent so far; straight on
        # costs nothing more.
        lb = np.zeros(len(created))
        for obstacle, must in to_pass:
            lb = np.maximum(lb, _steps_to_pass(obstacle, must, created, created_s, k, H, slow,
                                               allowed_moves))  # fmt: skip
        lb = w.time * lb + w.energy * created_e
        alive = np.flatnonzero(~passed & (lb < best_cost))
        if not len(alive):
            break
        states, energy, last = created[alive], created_e[alive], created_last[alive]
        elapsed = created_s[alive]
        expanded += len(states)
        nxt = states[:, None, :, :] + jm[None, :, :, :]  # (S, J, n, 2)
        ok = np.ones(nxt.shape[:2], dtype=bool)
        for obstacle in problem.obstacles:
            if slow:
                obs_now = obstacle.at(elapsed)[:, None, None, :]  # (S, 1, 1, 2)
                after = elapsed[:, None] + jd[None, :]  # (S, J)
                obs_next = obstacle.at(after)[:, :, None, :]
            else:
                obs = obstacle.cells
                obs_now, obs_next = obs[k], obs[k + 1]
            # The closest point of the step, its end included.
            during = closest_in_step_d2(states[:, None] - obs_now, nxt - obs_next)  # (S, J, n)
            ok &= (during >= obstacle.inflated_radius_cells**2).all(axis=2)
        ok &= (np.abs(nxt[..., 1]) <= problem.half_width_cells).all(axis=2)
        if slow:
            d_last = np.where(DIAGONAL[last].any(axis=1), problem.slow_factor, 1.0)  # (S,)
            v_last = MOVES[last] / d_last[:, None, None]  # (S, n, 2)
            v_now = jm / jd[:, None, None]  # (J, n, 2)
            change2 = ((v_now[None] - v_last[:, None]) ** 2).sum(axis=3)  # (S, J, n)
            limit = problem.max_turn_cells * np.minimum(d_last[:, None], jd[None, :])
            ok &= (change2 <= (limit**2 + 1e-9)[:, :, None]).all(axis=2)
        else:
            ok &= (TURN2[last[:, None, :], joint[None, :, :]] <= turn_limit2).all(axis=2)
        if n > 1:
            twice_mid = nxt + states[:, None]
            moving = joint != STAY
            for a, b in itertools.combinations(range(n), 2):
                ok &= (nxt[:, :, a] != nxt[:, :, b]).any(axis=2)
                both = moving[:, a] & moving[:, b]
                same_mid = (twice_mid[:, :, a] == twice_mid[:, :, b]).all(axis=2)
                ok &= ~(same_mid & both[None, :])
                turned = (joint[:, a] != joint[:, b])[None, :]
                a_into_b = (nxt[:, :, a] == states[:, None, b]).all(axis=2)
                b_into_a = (nxt[:, :, b] == states[:, None, a]).all(axis=2)
                ok &= ~((a_into_b | b_into_a) & turned)
        local, move = np.nonzero(ok)
        cand = nxt[local, move]
        cand_e = energy[local] + je[move]
        cand_s = elapsed[local] + jd[move]
        # Keep the cheapest way into each joint state (with the last moves, when they limit
        # the next ones, and the time elapsed, when steps may be slow).
        keys = cand.reshape(len(cand), -1)
        if math.isfinite(problem.max_turn_cells):
            keys = np.concatenate([keys, joint[move]], axis=1)
        if slow:
            keys = np.concatenate([keys, np.rint(4 * cand_s).astype(np.int64)[:, None]], axis=1)
        order = np.lexsort((cand_e, *keys.T[::-1]))
        keys, cand, cand_e, cand_s = keys[order], cand[order], cand_e[order], cand_s[order]
        parent, move = alive[local[order]], move[order]
        first = np.ones(len(keys), dtype=bool)
        first[1:] = (keys[1:] != keys[:-1]).any(axis=1)
        created, created_e, created_s = cand[first], cand_e[first], cand_s[first]
        created_last = joint[move[first]]
        history.append((parent[first], move[first]))
    if best_at is None:
        return best
    k, node, e, dev = best_at
    # Walk back through the parents to the rule that led here.
    moves = []
    for step in range(k - 1, -1, -1):
        parent, move = history[step]
        moves.append(joint[move[node]])
        node = int(parent[node])
    rule = np.array(moves[::-1]).T if moves else np.zeros((n, 0), dtype=np.int64)
    return ExactResult(best_cost, k, e, dev, rule, expanded)


def _steps_to_pass(
    obstacle: GridObstacle,
    must: np.ndarray,
    states: np.ndarray,
    elapsed: np.ndarray,
    k: int,
    horizon: int,
    slow: bool,
    allowed_moves: np.ndarray,
) -> np.ndarray:
    """``(S,)``: a lower bound on the cruise steps from the start until every drone in the
    obstacle's way (``must``) is past its line, from ``states`` ``(S, n, 2)`` at step ``k``
    (``elapsed`` cruise steps), each advancing along the pass direction as fast as a move
    can."""
    d = np.asarray(obstacle.pass_direction)
    # The most a move can advance a drone along d (1 cell straight on in the paper's case).
    reach = float(np.max(allowed_moves @ d))
    along = states @ d  # (S, n)
    if slow:
        # Steps last a cruise step or more: in the time left the drones advance along d at
        # most ``reach`` a cruise step, while the line moves on at ``line_rate``.
        line = obstacle.lines()
        line_rate = float((obstacle.at(1.0) - obstacle.at(0.0)) @ d)
        behind = line[0] + line_rate * elapsed[:, None] - along[:, must]  # (S, m)
        closing = reach - line_rate
        need = np.where(behind < 0.0, 0.0, behind / closing if closing > 1e-12 else np.inf)
        bound: np.ndarray = elapsed + np.maximum(1.0, need.max(axis=1))
        return bound
    ahead = np.arange(1, horizon - k + 1)  # steps from now
    u = along[:, must, None] + reach * ahead[None, None, :]  # (S, m, steps)
    past_all = (u > obstacle.lines()[k + 1 :][None, None, :]).all(axis=1)  # (S, steps)
    first = np.where(past_all.any(axis=1), past_all.argmax(axis=1) + 1, horizon - k + 1)
    return (k + first).astype(float)
