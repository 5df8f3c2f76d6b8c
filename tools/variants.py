"""Methods compared over seeded random encounters: mission-time ratios, collisions, safety.

    python -m tools.variants [--variants 50] [--seed 2024] [--route-m 140] [--json FILE]
                             [--workers 2] [--margin 2.0] [--set KEY=VALUE ...] [--store FILE]
                             [--obstacles 1-4] [--sizes 3,5,8]

Each variant is a V of 3, 5, 8, 12 or 16 drones (in turn, or ``--sizes``) flying a route
shorter than the paper's, and one obstacle drawn at random (``--obstacles LO-HI``: LO to HI
of them, the others meeting the reference 40–75 % along the route): its offset across the
route (within the formation's half-width plus its radius), speed 0–3 m/s, heading, radius
1–6 m. The obstacle is placed so that, moving at constant velocity, it is at that offset from
the route just when the reference centroid passes it, about 55 % along the route; draws whose
obstacle would start near the formation or barely move relative to the swarm are drawn
again. Every variant flies without the obstacle, then with cpsr, unique and orca; the
table gives per method the distribution of mission time / no-obstacle time (median, p90,
max), collisions, safety-filter interventions and how many missions completed, with the
costs beside the ratio (time lost, extra path, peak speed, time above cruise, energy).
``--margin`` sets the speed margin (``max_speed_m_s`` = margin × cruise; at 1.0 ground lost
is lost for good) and ``--set`` changes any scenario key in every flight (``--set
sim.conditions=field``). Flights are stored as they finish (``--store``): run it again and
only missing ones are flown. Variants are a pure function of ``--seed``: the same seed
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
from flightsw.core.formation import formation_slots_fr_m
from flightsw.overrides import apply_overrides
from flightsw.scenario_file import load_scenario
from sitl.encounters import Encounter, on_route
from tools.benchlib import ROOT, write_report
from tools.sweep import add_sweep_arguments, cost_spreads, costs, fly_keyed, fmt, spread

SIZES = (3, 5, 8, 12, 16)
METHODS = ("cpsr", "unique", "orca")
MEET_FRACTION = 0.55
"""Where along the route the (first) obstacle crosses the reference's path."""
MORE_MEET_FRACTIONS = (0.4, 0.75)
"""Where along the route any further obstacle does, drawn uniformly."""


def make_variant(
    base: Scenario,
    index: int,
    rng: np.random.Generator,
    route_m: float,
    obstacles: tuple[int, int] = (1, 1),
    sizes: tuple[int, ...] = SIZES,
):
    """Variant ``index`` of ``base``: (scenario, the draw that made it). ``obstacles``: the
    least and most obstacles it meets; one meets the reference at :data:`MEET_FRACTION`
    along the route, the others at :data:`MORE_MEET_FRACTIONS`. Its swarm size is the next
    of ``sizes`` in turn."""
    size = sizes[index % len(sizes)]
    swarm = msgspec.structs.replace(base.swarm, size=size, formation="v")
    slots = formation_slots_fr_m(swarm)[:size]
    half_width = float(np.abs(slots[:, 1]).max())
    start = np.asarray(base.mission.start_ne_m, float)
    spawn_ne = start + np.column_stack([-slots[:, 1], slots[:, 0]])  # forward = east

    def draw_obstacle(fraction: float) -> tuple[Encounter, dict]:
        cruise = swarm.cruise_speed_m_s
        # The reference reaches the meeting point this long after departure (plus form-up).
        s_meet = fraction * route_m
        t_meet = 2.5 + cruise / (2.0 * swarm.max_accel_m_s2) + s_meet / cruise
        while True:
            radius = float(rng.uniform(1.0, 6.0))
            offset = float(rng.uniform(-1.0, 1.0)) * (half_width + radius)
            speed = float(rng.uniform(0.0, 3.0))
            heading = float(rng.uniform(0.0, 2.0 * math.pi))
            vel = speed * np.array([math.cos(heading), math.sin(heading)])
            meet = start + np.array([-offset, s_meet])  # offset to the right = south
            encounter = Encounter(
                (float(meet[0]), float(meet[1])), t_meet, (float(vel[0]), float(vel[1])), radius
            )
            obs0 = encounter.start_ne_m()
            rel_speed = float(np.linalg.norm(vel - np.array([0.0, cruise])))
            gap = float(np.linalg.norm(spawn_ne - obs0, axis=1).min()) - radius
            if rel_speed >= 0.5 and gap >= 30.0:
                return encounter, {
                    "radius_m": radius, "offset_m": offset, "speed_m_s": speed,
                    "heading_deg": math.degrees(heading),
                }  # fmt: skip

    first, first_draw = draw_obstacle(MEET_FRACTION)
    encounters = [first]
    draw = {"variant": index, "drones": size, **first_draw}
    lo, hi = obstacles
    if hi > 1:
        count = int(rng.integers(lo, hi + 1))
        more = [draw_obstacle(float(rng.uniform(*MORE_MEET_FRACTIONS))) for _ in range(count - 1)]
        encounters += [e for e, _ in more]
        draw |= {"obstacles": count, "more_obstacles": [d for _, d in more]}
    scenario = on_route(
        msgspec.structs.replace(base, swarm=swarm), route_m, [e.obstacle() for e in encounters],
        time_limit_s=route_m / swarm.cruise_speed_m_s + 150.0, name=f"variant_{index:03d}",
    ).with_method(seed=index + 1)  # fmt: skip
    return scenario, draw


def make_variants(
    n: int,
    seed: int,
    route_m: float,
    obstacles: tuple[int, int] = (1, 1),
    sizes: tuple[int, ...] = SIZES,
) -> list[tuple[Scenario, dict]]:
    base = load_scenario(ROOT / "configs" / "scenarios" / "paper_v3.toml")
    rng = np.random.default_rng(seed)
    return [make_variant(base, i, rng, route_m, obstacles, sizes) for i in range(n)]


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
    parser.add_argument("--seed", type=int, default=2024, help="seed of the variant draws")
    parser.add_argument("--route-m", type=float, default=140.0, help="route length (m)")
    parser.add_argument(
        "--margin", type=float, default=None, help="speed margin (max speed / cruise)"
    )
    parser.add_argument(
        "--obstacles", type=obstacle_range, default=(1, 1), metavar="N|LO-HI",
        help="obstacles per variant, drawn uniformly from LO to HI (default 1)",
    )  # fmt: skip
    parser.add_argument(
        "--sizes", type=swarm_sizes, default=SIZES, metavar="N,N,...",
        help="swarm sizes the variants take in turn (default 3,5,8,12,16)",
    )  # fmt: skip
    add_sweep_arguments(parser, "variants", png=False)
    parser.set_defaults(store=None)  # kept only when asked for (--store FILE)
    args = parser.parse_args(argv)

    made = make_variants(args.variants, args.seed, args.route_m, args.obstacles, args.sizes)
    overrides = list(args.overrides)
    if args.margin is not None:
        speed = args.margin * made[0][0].swarm.cruise_speed_m_s
        overrides.insert(0, f"swarm.max_speed_m_s={speed!r}")
    tag = f"{args.seed}/{args.route_m:g}/{'|'.join(overrides)}"
    if args.obstacles != (1, 1):
        tag += "/obstacles={}-{}".format(*args.obstacles)
    if args.sizes != SIZES:
        tag += "/sizes=" + ",".join(map(str, args.sizes))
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
    for size in args.sizes:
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
        "seed": args.seed, "route_m": args.route_m, "workers": args.workers, "wall_s": wall,
        "overrides": overrides, "obstacles": list(args.obstacles), "reaction_s": reaction,
        "summary": summary, "by_size": by_size, "variants": variants,
    }  # fmt: skip
    write_report(args.json, report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
