"""Avoidance planner benchmark: latency, convergence, optimality gap, time margin.

    python -m tools.bench_avoidance [--cases 30] [--json FILE]

1. Planner latency (grid + GA + waypoints, ``make_plan``) p50 / p99 over ``--cases`` seeded
   random encounters for swarms of 3, 8, 16 and 32 (two-layer V), measured side by side.
2. GA best fitness against generation (mean over the cases, relative to the final best).
3. Optimality gap of the GA against the exact branch-and-bound solution of the same grid
   model, on small instances (2 and 3 drones, horizons up to 9 steps), and, for 5, 8 and 16
   drones, the spread of its default budget over seeds against long runs.
4. For the paper scenarios: the time from the raised threat to the predicted impact, and
   how much of it the plan leaves (minus the planner's latency and the commit delay).
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from flightsw.core.avoidance import GridFrame, build_problem, cell_size_m
from flightsw.core.avoidance_exact import solve_exact
from flightsw.core.formation import v2_slots_fr_m, v_slots_fr_m
from flightsw.core.ga import GAParams, evolve
from flightsw.core.messages import ObstacleEstimate
from flightsw.core.planner import PlannerParams, PlanRequest, make_plan
from flightsw.core.tshape import fr_to_ne
from flightsw.scenario_file import load_scenario
from sitl.fastsim import run_fast
from tools.benchlib import ROOT, write_report

MIN_SEP = 2.0
MAX_ACCEL = 2.0
"""The paper scenarios' vehicles (m/s²): no plan turns sharper than they can."""


def random_request(n: int, rng: np.random.Generator, seed: int) -> PlanRequest:
    slots = (v_slots_fr_m if n <= 3 else v2_slots_fr_m)(n, 8.0)
    slots = slots - slots.mean(axis=0)
    heading = rng.uniform(-math.pi, math.pi)
    radius = rng.uniform(1.0, 6.0)
    obs_fr = np.array([slots[:, 0].max() + rng.uniform(20, 35) + radius, rng.uniform(-10, 10)])
    speed, course = rng.uniform(0, 3), rng.uniform(-math.pi, math.pi)
    vel_fr = np.array([speed * math.cos(course), speed * math.sin(course)])
    drones = fr_to_ne(slots, heading)
    obs, vel = fr_to_ne(obs_fr, heading), fr_to_ne(vel_fr, heading)
    return PlanRequest(
        proposer_id=1, epoch=1, t0_s=0.0, heading_rad=heading, reference_ne_m=(0.0, 0.0),
        vehicle_ids=tuple(range(1, n + 1)),
        vehicles_ne_m=tuple((float(a), float(b)) for a, b in drones),
        obstacle_ne_m=(float(obs[0]), float(obs[1])),
        obstacle_vel_ne_m_s=(float(vel[0]), float(vel[1])), obstacle_radius_m=radius,
        uncertainty_margin_m=0.5, min_separation_m=MIN_SEP, cruise_speed_m_s=2.0,
        max_speed_m_s=4.0, seed=seed, max_accel_m_s2=MAX_ACCEL,
    )  # fmt: skip


def _percentile(sorted_ms: list[float], q: float) -> float:
    return sorted_ms[min(len(sorted_ms) - 1, math.ceil(q * len(sorted_ms)) - 1)]


def latency_table(cases: int) -> list[dict]:
    """Both budgets side by side: generations only (the fast simulator), and generations
    plus the wall-time budget (the agent runtime), with what the budget costs in score."""
    rows = []
    params = PlannerParams()
    for n in (3, 8, 16, 32):
        rng = np.random.default_rng(n)
        reqs = [random_request(n, rng, i) for i in range(cases)]
        make_plan(reqs[0], params)  # warm-up
        free, bounded, ratio = [], [], []
        for req in reqs:
            t = time.perf_counter()
            full = make_plan(req, params)
            free.append(1000.0 * (time.perf_counter() - t))
            t = time.perf_counter()
            quick = make_plan(req, params, clock=time.perf_counter)
            bounded.append(1000.0 * (time.perf_counter() - t))
            # An obstacle that draws away faster than the swarm needs no manoeuvre: both
            # plans are straight on with score 0.
            if full.score > 0.0:
                ratio.append(quick.score / full.score)
            else:
                ratio.append(1.0 if quick.score == 0.0 else math.inf)
        free.sort()
        bounded.sort()
        rows.append({
            "drones": n,
            "p50_ms": statistics.median(free),
            "p99_ms": _percentile(free, 0.99),
            "budgeted_p50_ms": statistics.median(bounded),
            "budgeted_p99_ms": _percentile(bounded, 0.99),
            "budgeted_score_ratio_mean": float(np.mean(ratio)),
            "budgeted_score_ratio_worst": float(np.max(ratio)),
        })  # fmt: skip
    return rows


def _problem(req: PlanRequest):
    cell = cell_size_m(MIN_SEP)
    frame = GridFrame(np.zeros(2), req.heading_rad, cell, cell / 2.0, 0.0)
    return build_problem(
        drones_ne_m=np.asarray(req.vehicles_ne_m),
        obstacles=[
            ObstacleEstimate(
                ne_m=req.obstacle_ne_m,
                vel_ne_m_s=req.obstacle_vel_ne_m_s,
                radius_m=req.obstacle_radius_m,
                uncertainty_margin_m=0.5,
            )
        ],
        frame=frame,
        min_separation_m=MIN_SEP,
        max_speed_m_s=4.0,
        max_accel_m_s2=MAX_ACCEL,
    )


def convergence(cases: int) -> dict:
    out = {}
    for n in (3, 8, 16, 32):
        rng = np.random.default_rng(100 + n)
        curves = []
        for i in range(cases):
            problem = _problem(random_request(n, rng, i))
            fixed = GAParams(patience=10**6, patience_many=10**6)  # every generation: the curve
            hist = evolve(problem, fixed, i).best_fitness
            curves.append(np.asarray(hist) / hist[-1])
        out[n] = np.mean(curves, axis=0).tolist()
    return out


def optimality_gap(cases: int) -> dict:
    gaps = []
    for i in range(cases):
        rng = np.random.default_rng(1000 + i)
        n = 2 + i % 2
        cell = cell_size_m(MIN_SEP)
        frame = GridFrame(np.zeros(2), 0.0, cell, cell / 2.0, 0.0)
        drones = np.array([[0.0, 0.0], [-5.0, 5.0], [-5.0, -5.0]])[:n] + rng.normal(0, 0.3, (n, 2))
        obs = np.array([rng.uniform(16, 24), rng.uniform(-4, 4)])
        vel = np.array([rng.uniform(-2, 0), rng.uniform(-0.5, 0.5)])
        problem = build_problem(
            drones_ne_m=drones,
            obstacles=[
                ObstacleEstimate(
                    ne_m=(float(obs[0]), float(obs[1])),
                    vel_ne_m_s=(float(vel[0]), float(vel[1])),
                    radius_m=rng.uniform(1, 3),
                    uncertainty_margin_m=0.3,
                )
            ],
            frame=frame,
            min_separation_m=MIN_SEP,
            max_speed_m_s=4.0,
            max_horizon=9,
            max_accel_m_s2=MAX_ACCEL,
        )
        ga = float(evolve(problem, GAParams(), i).evaluation.cost[0])
        exact = solve_exact(problem, upper_bound=ga + 1e-6)
        best = exact.fitness if exact.rule is not None else ga
        gaps.append((ga - best) / best)
    return {"cases": cases, "mean_gap": float(np.mean(gaps)), "worst_gap": float(np.max(gaps)),
            "optimal_share": float(np.mean(np.asarray(gaps) < 1e-9))}  # fmt: skip


LONG_RUN = GAParams(population=200, generations=150, patience=40, patience_many=40)
"""The reference for larger swarms, where the exact solver cannot go: the best of two long
GA runs and the runs measured."""


def relative_gap(cost: float, best: float) -> float:
    """How far a plan's cost is above the best known, as a fraction of it; where the best
    costs nothing (the obstacle disturbs nobody), 0 for a plan that costs nothing too and 1
    for any other."""
    return (cost - best) / best if best > 0 else float(cost > 0)


def spread_large(cases: int, seeds: int = 5) -> list[dict]:
    """The GA's default budget over ``seeds`` seeds against :data:`LONG_RUN`, on random
    encounters of 5, 8 and 16 drones: how far its cost is from the best known, and how
    often it is within 1 % of it."""
    rows = []
    for n in (5, 8, 16):
        rng = np.random.default_rng(200 + n)
        gaps = []
        for i in range(cases):
            problem = _problem(random_request(n, rng, i))
            runs = [float(evolve(problem, GAParams(), s).evaluation.cost[0]) for s in range(seeds)]
            long = [float(evolve(problem, LONG_RUN, 100 + s).evaluation.cost[0]) for s in (0, 1)]
            best = min(runs + long)
            gaps += [relative_gap(c, best) for c in runs]
        gaps = np.asarray(gaps)
        rows.append({"drones": n, "runs": len(gaps), "mean_gap": float(gaps.mean()),
                     "worst_gap": float(gaps.max()),
                     "within_1pct": float(np.mean(gaps <= 0.01))})  # fmt: skip
    return rows


def paper_margins() -> list[dict]:
    rows = []
    for name in ("paper_v3", "paper_v8"):
        m = run_fast(load_scenario(ROOT / "configs" / "scenarios" / f"{name}.toml")).metrics
        ev = m.obstacle_events[0]
        latency_s = max(m.plan_latency_ms) / 1000.0
        commit = PlannerParams().commit_delay_s
        rows.append({
            "scenario": name,
            "threat_s": ev.threat_s,
            "time_to_impact_at_threat_s": ev.threat_time_to_impact_s,
            "planner_max_ms": max(m.plan_latency_ms),
            "margin_s": ev.threat_time_to_impact_s - latency_s - commit,
            "collisions": m.collisions,
        })  # fmt: skip
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=30)
    parser.add_argument("--gap-cases", type=int, default=20)
    parser.add_argument("--json", type=Path, default=ROOT / "runs" / "bench_avoidance.json")
    args = parser.parse_args(argv)
    report = {"latency": latency_table(args.cases)}
    budget_ms = 1000 * PlannerParams().wall_budget_s
    print(
        f"planner latency over {args.cases} encounters; 'budget': + {budget_ms:.0f} ms wall budget"
    )
    print(f"{'drones':>6} {'p50 ms':>8} {'p99 ms':>8} {'budget p50':>11} {'budget p99':>11} "
          f"{'score ratio mean/worst':>23}")  # fmt: skip
    for r in report["latency"]:
        ratio = f"{r['budgeted_score_ratio_mean']:.3f} / {r['budgeted_score_ratio_worst']:.3f}"
        budget = f"{r['budgeted_p50_ms']:>11.1f} {r['budgeted_p99_ms']:>11.1f}"
        print(f"{r['drones']:>6} {r['p50_ms']:>8.1f} {r['p99_ms']:>8.1f} {budget} {ratio:>23}")
    report["convergence"] = convergence(max(5, args.cases // 3))
    print("\nbest fitness / final best, by generation (mean over cases)")
    gens = [0, 1, 2, 5, 10, 20, 40]
    print(f"{'drones':>6} " + " ".join(f"{'g' + str(g):>6}" for g in gens))
    for n, curve in report["convergence"].items():
        print(f"{n:>6} " + " ".join(f"{curve[min(g, len(curve) - 1)]:>6.3f}" for g in gens))
    report["optimality_gap"] = optimality_gap(args.gap_cases)
    g = report["optimality_gap"]
    print(f"\nGA vs exact ({g['cases']} cases, 2-3 drones): mean gap "
          f"{100 * g['mean_gap']:.2f} %, worst {100 * g['worst_gap']:.2f} %, "
          f"optimal in {100 * g['optimal_share']:.0f} %")  # fmt: skip
    report["spread_large"] = spread_large(max(4, args.gap_cases // 2))
    print(f"\nGA (5 seeds) vs the best of them and two long runs "
          f"({LONG_RUN.population} x {LONG_RUN.generations})")  # fmt: skip
    print(f"{'drones':>6} {'runs':>5} {'mean gap':>9} {'worst gap':>10} {'within 1 %':>11}")
    for r in report["spread_large"]:
        print(f"{r['drones']:>6} {r['runs']:>5} {100 * r['mean_gap']:>8.2f}% "
              f"{100 * r['worst_gap']:>9.1f}% {100 * r['within_1pct']:>10.0f}%")  # fmt: skip
    report["paper_margins"] = paper_margins()
    print(f"\n{'scenario':>9} {'threat s':>9} {'to impact s':>12} {'planner ms':>11} "
          f"{'margin s':>9}")  # fmt: skip
    for r in report["paper_margins"]:
        print(f"{r['scenario']:>9} {r['threat_s']:>9.2f} {r['time_to_impact_at_threat_s']:>12.2f} "
              f"{r['planner_max_ms']:>11.1f} {r['margin_s']:>9.2f}")  # fmt: skip
    write_report(args.json, report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
