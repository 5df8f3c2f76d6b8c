"""Methods compared over seeded random encounters: mission-time ratios, collisions, safety.

    python -m tools.variants [--variants 50] [--family configs/families/variants.toml]
                             [--seed 2024] [--route-m 140] [--obstacles 1-4] [--sizes 3,5,8]
                             [--workers 2] [--margin 2.0] [--set KEY=VALUE ...] [--store FILE]
                             [--json FILE]

The variants are the first ``--variants`` encounters of an encounter family
(:class:`sitl.encounters.EncounterFamily`; ``--seed``, ``--route-m``, ``--obstacles`` and
``--sizes`` change the file's fields). The default family, ``configs/families/variants.toml``:
a V of 3, 5, 8, 12 or 16 drones (in turn) flying a route shorter than the paper's, and one
obstacle drawn at random (``--obstacles LO-HI``: LO to HI of them, the others meeting the
reference 40–75 % along the route): its offset across the route (within the formation's
half-width plus its radius), speed 0–3 m/s, heading, radius 1–6 m. The obstacle is placed
so that, moving at constant velocity, it is at that offset from the route just when the
reference centroid passes it, about 55 % along the route; draws whose obstacle would start
near the formation or barely move relative to the swarm are drawn again. Every variant
flies without the obstacle, then with cpsr, unique and orca; the
table gives per method the distribution of mission time / no-obstacle time (median, p90,
max), collisions, safety-filter interventions and how many missions completed, with the
costs beside the ratio (time lost, extra path, peak speed, time above cruise, energy).
``--margin`` sets the speed margin (``max_speed_m_s`` = margin × cruise; at 1.0 ground lost
is lost for good) and ``--set`` changes any scenario key in every flight (``--set
sim.conditions=field``). Flights are stored as they finish (``--store``): run it again and
only missing ones are flown. Variants are a pure function of the family: the same seed
gives the same variants.
"""

from __future__ import annotations

import argparse
import math
import sys
import time

import msgspec
import numpy as np

from flightsw.core.config import Scenario
from flightsw.overrides import apply_overrides
from sitl.encounters import EncounterFamily, draw_encounters
from tools.benchlib import ROOT, write_report
from tools.sweep import (
    add_sweep_arguments,
    cost_spreads,
    costs,
    family_file,
    fly_keyed,
    fmt,
    spread,
)  # fmt: skip

SIZES = (3, 5, 8, 12, 16)
"""The default family's swarm sizes (``configs/families/variants.toml``)."""
METHODS = ("cpsr", "unique", "orca")
FAMILY = ROOT / "configs" / "families" / "variants.toml"


def with_fields(
    family: EncounterFamily,
    seed: int | None = None,
    route_m: float | None = None,
    obstacles: tuple[int, int] | None = None,
    sizes: tuple[int, ...] | None = None,
) -> EncounterFamily:
    """``family`` with the fields the command line gives (``None``: the file's)."""
    changed: dict = {"seed": seed, "route_m": route_m, "sizes": sizes and list(sizes)}
    changed["obstacles"] = obstacles and list(obstacles)
    return msgspec.structs.replace(family, **{k: v for k, v in changed.items() if v is not None})


def swarm_sizes(text: str) -> tuple[int, ...]:
    """``--sizes``: comma-separated swarm sizes, each 1 to 64."""
    try:
        sizes = tuple(int(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected sizes like 3,5,8, got {text!r}") from None
    if not sizes or not all(1 <= n <= 64 for n in sizes):
        raise argparse.ArgumentTypeError(f"expected sizes from 1 to 64, got {text!r}")
    return sizes


def obstacle_range(text: str) -> tuple[int, int]:
    """``--obstacles``: ``N`` or ``LO-HI`` (1 to 8)."""
    lo, _, hi = text.partition("-")
    try:
        pair = (int(lo), int(hi or lo))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected N or LO-HI, got {text!r}") from None
    if not 1 <= pair[0] <= pair[1] <= 8:
        raise argparse.ArgumentTypeError(f"expected 1 <= LO <= HI <= 8, got {text!r}")
    return pair


def reaction_s(scenario: Scenario) -> float:
    """The shortest time in which a vehicle at rest across the obstacle's path can move
    the safety distance sideways at its acceleration limit: an obstacle that reaches it
    sooner after it is first seen cannot be avoided by any method."""
    swarm = scenario.swarm
    return math.sqrt(2.0 * swarm.min_separation_m / swarm.max_accel_m_s2)


def seen_late(run: dict, reaction: float) -> bool:
    """Was an obstacle's safety distance breached less than ``reaction`` seconds after that
    obstacle's first detection (or before it)? Then the sensors, not the method, let it
    through. (Flights stored before the per-obstacle times: the first detection of any.)"""
    by_obstacle = run.get("first_violation_by_obstacle_s")
    if by_obstacle:  # each breached obstacle against its own first detection
        seen_each = run["first_detection_by_obstacle_s"]
        return any(
            b is not None and (s is None or b - s < reaction)
            for b, s in zip(by_obstacle, seen_each, strict=True)
        )
    breach, seen = run["first_obstacle_violation_s"], run["first_detection_s"]
    return breach is not None and (seen is None or breach - seen < reaction)


def summarise(variants: list[dict], reaction: float) -> dict:
    out = {}
    for method in METHODS:
        runs = [v[method] for v in variants]
        late = [seen_late(r, reaction) for r in runs]

        def col(name: str, worst: str = "max", runs=runs) -> dict:
            return spread((r[name] for r in runs), worst)

        out[method] = {
            "runs": len(runs),
            "completed": sum(r["completed"] for r in runs),
            "ratio": col("ratio"),
            "ratio_median": spread_median(r["ratio"] for r in runs),
            **cost_spreads(runs),
            "collisions": sum(r["collisions"] for r in runs),
            "missions_with_collision": sum(r["collisions"] > 0 for r in runs),
            "missions_seen_late": sum(late),
            "collisions_seen_in_time": sum(
                r["collisions"] for r, x in zip(runs, late, strict=True) if not x
            ),
            "safety_interventions": sum(r["safety_interventions"] for r in runs),
            "min_separation_m": col("min_separation_m", "min"),
            "min_obstacle_clearance_m": col("min_obstacle_clearance_m", "min"),
            "threat_raised": sum(r["threat_s"] is not None for r in runs),
            "handovers": sum(r["leader_changes"] > 0 for r in runs),
        }
    return out


def spread_median(values) -> float | None:
    known = [v for v in values if v is not None]
    return float(np.median(known)) if known else None


def print_summary(summary: dict, n: int, reaction: float) -> None:
    head = (
        f"{'method':<7} {'done':>7} {'mean×':>6} {'med':>6} {'p10':>6} {'p90':>6} {'worst':>6} "
        f"{'lost s':>6} {'+path%':>6} {'peak':>5} {'>cruise':>7} {'energy×':>7} {'coll':>4} "
        f"{'late':>4} {'coll*':>5} "
        f"{'safety':>6} {'sep min':>7} {'clr min':>7} {'clr p10':>7} {'hand':>4}"
    )
    print(head)
    print("-" * len(head))
    for method, s in summary.items():
        r = s["ratio"]
        print(
            f"{method:<7} {s['completed']:>3}/{s['runs']:<3} {fmt(r['mean']):>6} "
            f"{fmt(s['ratio_median']):>6} {fmt(r['p10']):>6} {fmt(r['p90']):>6} "
            f"{fmt(r['worst']):>6} {fmt(s['time_lost_s']['mean'], '.1f'):>6} "
            f"{fmt(s['extra_path_pct']['mean'], '.1f'):>6} "
            f"{fmt(s['peak_speed_m_s']['mean'], '.2f'):>5} "
            f"{fmt(s['time_above_cruise_s']['mean'], '.1f'):>7} "
            f"{fmt(s['energy_ratio']['mean']):>7} {s['collisions']:>4} "
            f"{s['missions_seen_late']:>4} {s['collisions_seen_in_time']:>5} "
            f"{s['safety_interventions']:>6} {fmt(s['min_separation_m']['worst'], '.2f'):>7} "
            f"{fmt(s['min_obstacle_clearance_m']['worst'], '.2f'):>7} "
            f"{fmt(s['min_obstacle_clearance_m']['p10'], '.2f'):>7} {s['handovers']:>4}"
        )
    print(
        f"\n{n} variants. ×: mission time / no-obstacle time of the same variant (missions "
        "that completed; mean, median, p10, p90, worst); lost s: time lost at the goal; "
        "+path%: extra path over the no-obstacle flight; peak: peak speed (m/s, mean); "
        ">cruise: time per drone above cruise (s); energy×: energy / no-obstacle energy; "
        "coll: collision onsets summed; late: missions whose obstacle breached the safety "
        "distance sooner after its first detection than a vehicle can sidestep it "
        f"({reaction:.2f} s at the acceleration limit); coll*: collision onsets in the other "
        "missions; safety: safety-filter interventions; sep min / clr "
        "min: the worst over all missions (m), clr p10: the 10th percentile of the per-"
        "mission obstacle clearance; hand: missions in which the apex changed hands."
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variants", type=int, default=50)
    parser.add_argument(
        "--family", type=family_file, default=str(FAMILY), metavar="FILE",
        help="how the encounters are drawn (a file in configs/families/; default: variants.toml)",
    )  # fmt: skip
    parser.add_argument("--seed", type=int, help="seed of the draws (default: the family's)")
    parser.add_argument("--route-m", type=float, help="route length (m; default: the family's)")
    parser.add_argument(
        "--margin", type=float, default=None, help="speed margin (max speed / cruise)"
    )
    parser.add_argument(
        "--obstacles", type=obstacle_range, metavar="N|LO-HI",
        help="obstacles per variant, drawn uniformly from LO to HI (default: the family's)",
    )  # fmt: skip
    parser.add_argument(
        "--sizes", type=swarm_sizes, metavar="N,N,...",
        help="swarm sizes the variants take in turn (default: the family's)",
    )  # fmt: skip
    add_sweep_arguments(parser, "variants", png=False)
    parser.set_defaults(store=None)  # kept only when asked for (--store FILE)
    args = parser.parse_args(argv)

    family = with_fields(args.family, args.seed, args.route_m, args.obstacles, args.sizes)
    made = draw_encounters(family, args.variants)
    overrides = list(args.overrides)
    if args.margin is not None:
        speed = args.margin * made[0][0].swarm.cruise_speed_m_s
        overrides.insert(0, f"swarm.max_speed_m_s={speed!r}")
    tag = f"{family.seed}/{family.route_m:g}/{'|'.join(overrides)}"
    if family.obstacles != [1, 1]:
        tag += "/obstacles={}-{}".format(*family.obstacles)
    if tuple(family.sizes) != SIZES:
        tag += "/sizes=" + ",".join(map(str, family.sizes))
    flights = {}
    reaction = math.inf
    for i, (scenario, _) in enumerate(made):
        scenario = apply_overrides(scenario, overrides)
        reaction = min(reaction, reaction_s(scenario))
        flights[f"{tag}/{i}/none"] = scenario.without_obstacles().with_method("cpsr")
        for m in METHODS:
            flights[f"{tag}/{i}/{m}"] = scenario.with_method(m)
    wall0 = time.perf_counter()
    results = fly_keyed(flights, args.workers, args.store, args.scheduler)
    wall = time.perf_counter() - wall0

    variants = []
    for i, (_, draw) in enumerate(made):
        free = results[f"{tag}/{i}/none"]
        row = {**draw, "no_obstacle": free}
        for method in METHODS:
            flown = results[f"{tag}/{i}/{method}"]
            row[method] = {**flown, **costs(flown, free)}
        variants.append(row)
    summary = summarise(variants, reaction)
    print_summary(summary, len(variants), reaction)
    by_size = {}
    for size in family.sizes:
        rows = [v for v in variants if v["drones"] == size]
        by_size[size] = {
            "variants": len(rows),
            "wall_s": sum(v[k]["sim_wall_s"] for v in rows for k in ("no_obstacle", *METHODS)),
        }
    print(
        f"{len(flights)} missions in {wall:.1f} s wall on {args.workers} worker(s); "
        "simulator wall per size: "
        + ", ".join(f"{n}: {b['wall_s']:.0f} s" for n, b in by_size.items())
    )
    report = {
        "family": msgspec.to_builtins(family), "seed": family.seed, "route_m": family.route_m,
        "workers": args.workers, "wall_s": wall, "overrides": overrides,
        "obstacles": family.obstacles, "reaction_s": reaction,
        "summary": summary, "by_size": by_size, "variants": variants,
    }  # fmt: skip
    write_report(args.json, report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
