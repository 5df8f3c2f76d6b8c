"""Methods compared over seeded random encounters: mission-time ratios, collisions, safety.

    python tools/variants.py [--variants 50] [--seed 2024] [--route-m 140] [--json FILE]
                             [--workers 2]

Each variant is a V of 3, 5, 8, 12 or 16 drones (in turn) flying a route shorter than the
paper's, and one obstacle drawn at random: its offset across the route (within the
formation's half-width plus its radius), speed 0–3 m/s, heading, radius 1–6 m. The
obstacle is placed so that, moving at constant velocity, it is at that offset from the
route just when the reference centroid passes it, about 55 % along the route; draws whose
obstacle would start near the formation or barely move relative to the swarm are drawn
again. Every variant flies without the obstacle, then with cpsr, unique and orca; the
table gives per method the distribution of mission time / no-obstacle time (median, p90,
max), collisions, safety-filter interventions and how many missions completed. Variants
are a pure function of ``--seed``: the same seed gives the same variants.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import msgspec
import numpy as np
from benchlib import ROOT, write_report
from paper_table import fly_all

from flightsw.core.config import ObstacleConfig, Scenario
from flightsw.core.formation import formation_slots_fr_m
from flightsw.scenario_file import load_scenario

SIZES = (3, 5, 8, 12, 16)
METHODS = ("cpsr", "unique", "orca")
MEET_FRACTION = 0.55
"""Where along the route the obstacle crosses the reference's path."""


def make_variant(base: Scenario, index: int, rng: np.random.Generator, route_m: float):
    """Variant ``index`` of ``base``: (scenario, the draw that made it)."""
    size = SIZES[index % len(SIZES)]
    swarm = msgspec.structs.replace(base.swarm, size=size, formation="v")
    slots = formation_slots_fr_m(swarm)[:size]
    half_width = float(np.abs(slots[:, 1]).max())
    cruise = swarm.cruise_speed_m_s
    start = np.asarray(base.mission.start_ne_m, float)
    goal = start + np.array([0.0, route_m])  # east, as the paper's route
    # The reference reaches the meeting point this long after departure (plus the form-up).
    s_meet = MEET_FRACTION * route_m
    t_meet = 2.5 + cruise / (2.0 * swarm.max_accel_m_s2) + s_meet / cruise
    spawn_fr = slots  # the formation at the start, forward = east
    while True:
        radius = float(rng.uniform(1.0, 6.0))
        offset = float(rng.uniform(-1.0, 1.0)) * (half_width + radius)
        speed = float(rng.uniform(0.0, 3.0))
        heading = float(rng.uniform(0.0, 2.0 * math.pi))
        vel = speed * np.array([math.cos(heading), math.sin(heading)])
        meet = start + np.array([-offset, s_meet])  # offset to the right = south
        obs0 = meet - vel * t_meet
        rel_speed = float(np.linalg.norm(vel - np.array([0.0, cruise])))
        spawn_ne = start + np.column_stack([-spawn_fr[:, 1], spawn_fr[:, 0]])
        gap = float(np.linalg.norm(spawn_ne - obs0, axis=1).min()) - radius
        if rel_speed >= 0.5 and gap >= 30.0:
            break
    obstacle = ObstacleConfig(
        start_ne_m=[float(obs0[0]), float(obs0[1])],
        velocity_ne_m_s=[float(vel[0]), float(vel[1])],
        radius_m=radius,
    )
    mission = msgspec.structs.replace(
        base.mission,
        goal_ne_m=[float(goal[0]), float(goal[1])],
        time_limit_s=route_m / cruise + 150.0,
    )
    scenario = msgspec.structs.replace(
        base, name=f"variant_{index:03d}", swarm=swarm, mission=mission, obstacles=[obstacle]
    )
    scenario = scenario.with_method(seed=index + 1)
    draw = {
        "variant": index, "drones": size, "radius_m": radius, "offset_m": offset,
        "speed_m_s": speed, "heading_deg": math.degrees(heading),
    }  # fmt: skip
    return scenario, draw


def make_variants(n: int, seed: int, route_m: float) -> list[tuple[Scenario, dict]]:
    base = load_scenario(ROOT / "configs" / "scenarios" / "paper_v3.toml")
    rng = np.random.default_rng(seed)
    return [make_variant(base, i, rng, route_m) for i in range(n)]


def _pct(values: list[float], q: float) -> float | None:
    return float(np.percentile(values, q)) if values else None


def _min_known(runs: list[dict], key: str) -> float | None:
    return min((r[key] for r in runs if r[key] is not None), default=None)


def summarise(variants: list[dict]) -> dict:
    out = {}
    for method in METHODS:
        runs = [v[method] for v in variants]
        ratios = [r["ratio"] for r in runs if r["ratio"] is not None]
        out[method] = {
            "runs": len(runs),
            "completed": sum(r["completed"] for r in runs),
            "ratio_median": _pct(ratios, 50),
            "ratio_p90": _pct(ratios, 90),
            "ratio_max": max(ratios, default=None),
            "collisions": sum(r["collisions"] for r in runs),
            "missions_with_collision": sum(r["collisions"] > 0 for r in runs),
            "safety_interventions": sum(r["safety_interventions"] for r in runs),
            "safety_interventions_median": _pct([r["safety_interventions"] for r in runs], 50),
            "min_separation_m": _min_known(runs, "min_separation_m"),
            "min_obstacle_clearance_m": _min_known(runs, "min_obstacle_clearance_m"),
            "threat_raised": sum(r["threat_s"] is not None for r in runs),
        }
    return out


def _f(v, spec: str = ".3f") -> str:
    return "—" if v is None else format(v, spec)


def print_summary(summary: dict, n: int) -> None:
    head = (
        f"{'method':<7} {'done':>7} {'ratio med':>9} {'p90':>6} {'max':>6} {'coll':>5} "
        f"{'w/ coll':>7} {'safety':>6} {'saf med':>7} {'min sep':>7} {'obs clr':>7} "
        f"{'threat':>6}"
    )
    print(head)
    print("-" * len(head))
    for method, s in summary.items():
        print(
            f"{method:<7} {s['completed']:>3}/{s['runs']:<3} {_f(s['ratio_median']):>9} "
            f"{_f(s['ratio_p90']):>6} {_f(s['ratio_max']):>6} {s['collisions']:>5} "
            f"{s['missions_with_collision']:>7} {s['safety_interventions']:>6} "
            f"{_f(s['safety_interventions_median'], '.0f'):>7} "
            f"{_f(s['min_separation_m'], '.2f'):>7} {_f(s['min_obstacle_clearance_m'], '.2f'):>7} "
            f"{s['threat_raised']:>6}"
        )
    print(
        f"\n{n} variants. ratio: mission time / no-obstacle time of the same variant (missions "
        "that completed); coll: collision onsets summed; w/ coll: missions with any; safety: "
        "safety-filter interventions (sum, median per mission); min sep / obs clr: the worst "
        "over all missions, m; threat: missions in which a threat was raised."
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variants", type=int, default=50)
    parser.add_argument("--seed", type=int, default=2024, help="seed of the variant draws")
    parser.add_argument("--route-m", type=float, default=140.0, help="route length (m)")
    parser.add_argument("--workers", type=int, default=2, help="missions flown at once")
    parser.add_argument("--json", type=Path, default=ROOT / "runs" / "variants.json")
    args = parser.parse_args(argv)

    made = make_variants(args.variants, args.seed, args.route_m)
    jobs = []
    for scenario, _ in made:
        jobs.append(scenario.without_obstacles().with_method("cpsr"))
        jobs.extend(scenario.with_method(m) for m in METHODS)
    wall0 = time.perf_counter()
    results = fly_all(jobs, args.workers)
    wall = time.perf_counter() - wall0

    per = 1 + len(METHODS)
    variants = []
    for i, (_, draw) in enumerate(made):
        free, *flown = results[i * per : (i + 1) * per]
        base = free["mission_time_s"]
        row = {**draw, "no_obstacle": free}
        for method, r in zip(METHODS, flown, strict=True):
            t = r["mission_time_s"]
            row[method] = {**r, "ratio": None if t is None or base is None else t / base}
        variants.append(row)
    summary = summarise(variants)
    print_summary(summary, len(variants))
    by_size = {}
    for size in SIZES:
        rows = [v for v in variants if v["drones"] == size]
        by_size[size] = {
            "variants": len(rows),
            "wall_s": sum(v[k]["sim_wall_s"] for v in rows for k in ("no_obstacle", *METHODS)),
        }
    print(
        f"{len(jobs)} missions in {wall:.1f} s wall on {args.workers} worker(s); "
        "simulator wall per size: "
        + ", ".join(f"{n}: {b['wall_s']:.0f} s" for n, b in by_size.items())
    )
    report = {
        "seed": args.seed, "route_m": args.route_m, "workers": args.workers, "wall_s": wall,
        "summary": summary, "by_size": by_size, "variants": variants,
    }  # fmt: skip
    write_report(args.json, report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
