"""Where the dynamic leader changes: paper_v3's swarm against a sweep of encounters.

    python -m tools.leader_changes [--seeds 3] [--heading-deg 0] [--speeds 0,1,2,2.5,3]
        [--radii 1,3,6] [--offsets -8,-6,-4,-2,-1,0,1,2,4,6,8] [--route-m 150] [--workers N]
        [--scheduler tcp://HOST:8786] [--set KEY=VALUE] [--json FILE] [--store FILE]
    python -m tools.leader_changes --scenario configs/scenarios/handover_v3.toml [--seeds 20]
    python -m tools.leader_changes --family configs/families/variants.toml [--variants 50]

The 3-drone V of ``paper_v3`` (cpsr) meets one obstacle coming the other way along the
route, swept over its offset across the route (north of it, -8..8 m), its radius (1, 3,
6 m) and its speed (0..3 m/s); it starts where it enters the leader's sensor range about
30 s after the start, as in ``paper_v3``. ``--heading-deg`` turns its course that many
degrees off head-on (positive: coming from the swarm's right, 90: crossing the route
northwards, 180: overtaking it) about the point where, and the moment when, the head-on
obstacle meets the swarm's reference (its centroid, at cruise from 2.5 s), so that 0 is the
head-on sweep and any other heading meets the swarm as early. Each encounter is flown with
``--seeds`` seeds
(the seed moves the spawn positions, the sensor noise and the GA). The table gives, per
speed, how many encounters hand the apex over with every seed, with some, and with none,
and who took over; collisions are summed. An encounter whose hand-over depends on the seed
is a near-tie of the planner's scores, not a robust property of the encounter.

With ``--scenario FILE`` the tool flies that scenario as it is (its own swarm and
obstacles, ``--set`` applied) with each seed, and says in how many the apex changed hands.
With ``--family FILE`` it flies an encounter family's first ``--variants`` encounters (the
variants sweep's, ``configs/families/``), each with its own seed, and counts the hand-overs
per swarm size.

Flights are Dask tasks and are kept in a store as they finish (:mod:`tools.sweep`): an
interrupted sweep started again flies only what is missing.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections import Counter
from pathlib import Path

import msgspec
import numpy as np

from flightsw.core.config import Scenario
from flightsw.overrides import apply_overrides
from flightsw.scenario_file import load_scenario
from sitl.encounters import Encounter, EncounterFamily, draw_encounters, on_route
from tools.benchlib import ROOT, write_report
from tools.sweep import add_sweep_arguments, family_file, fly_keyed

OFFSETS_M = (-8.0, -6.0, -4.0, -2.0, -1.0, 0.0, 1.0, 2.0, 4.0, 6.0, 8.0)
RADII_M = (1.0, 3.0, 6.0)
SPEEDS_M_S = (0.0, 1.0, 2.0, 2.5, 3.0)
ENTRY_EAST_M = 85.5
"""Where a standing obstacle enters the leader's range at about 30 s (paper_v3's route)."""
DEPART_S = 2.5
"""About when the swarm's reference leaves the start (after the form-up)."""


def encounter(base: Scenario, north_m: float, radius_m: float, speed_m_s: float,
              route_m: float, seed: int, heading_deg: float = 0.0) -> Scenario:  # fmt: skip
    east0_m = ENTRY_EAST_M + 30.0 * speed_m_s  # the head-on obstacle's start
    cruise = base.swarm.cruise_speed_m_s
    meet_s = (east0_m + cruise * DEPART_S) / (cruise + speed_m_s)
    pivot = np.array([north_m, east0_m - speed_m_s * meet_s])
    h = math.radians(heading_deg)
    vel = speed_m_s * np.array([math.sin(h), -math.cos(h)])
    meeting = Encounter(
        (float(pivot[0]), float(pivot[1])), meet_s, (float(vel[0]), float(vel[1])), radius_m
    )
    return on_route(base, route_m, [meeting.obstacle()]).with_method("cpsr", seed=seed)


def summarise(encounters: list[dict]) -> list[dict]:
    rows = []
    for speed in sorted({e["speed_m_s"] for e in encounters}):
        group = [e for e in encounters if e["speed_m_s"] == speed]
        changed = [sum(r["leader_changes"] > 0 for r in e["runs"]) for e in group]
        seeds = len(group[0]["runs"])
        takers = Counter(r["final_leader"] for e in group for r in e["runs"] if r["leader_changes"])
        rows.append({
            "speed_m_s": speed,
            "encounters": len(group),
            "every_seed": sum(c == seeds for c in changed),
            "some_seeds": sum(0 < c < seeds for c in changed),
            "never": sum(c == 0 for c in changed),
            "new_leaders": dict(sorted(takers.items())),
            "collisions": sum(r["collisions"] for e in group for r in e["runs"]),
            "not_completed": sum(not r["completed"] for e in group for r in e["runs"]),
        })  # fmt: skip
    return rows


def _floats(text: str) -> tuple[float, ...]:
    return tuple(float(x) for x in text.split(","))


def print_table(rows: list[dict], seeds: int, heading_deg: float = 0.0) -> None:
    head = (f"{'speed m/s':>9} {'encounters':>10} {'every seed':>10} {'some':>5} {'never':>6} "
            f"{'new leader (runs)':>18} {'coll':>5}")  # fmt: skip
    print(head)
    print("-" * len(head))
    for r in rows:
        takers = ", ".join(f"UAV{k}: {v}" for k, v in r["new_leaders"].items()) or "—"
        print(
            f"{r['speed_m_s']:>9.1f} {r['encounters']:>10} {r['every_seed']:>10} "
            f"{r['some_seeds']:>5} {r['never']:>6} {takers:>18} {r['collisions']:>5}"
        )
    course = "Head-on" if heading_deg == 0.0 else f"{heading_deg:g} deg off head-on:"
    print(
        f"\n{course} encounters of paper_v3's V, {seeds} seed(s) each; every seed / some / "
        "never: encounters in which the apex changed hands with every seed, with some, with none."
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument(
        "--heading-deg",
        type=float,
        default=0.0,
        help="obstacle course off head-on (deg; positive from the right)",
    )
    parser.add_argument("--speeds", type=_floats, default=SPEEDS_M_S, help="m/s, comma-separated")
    parser.add_argument("--radii", type=_floats, default=RADII_M, help="m, comma-separated")
    parser.add_argument("--offsets", type=_floats, default=OFFSETS_M,
                        help="north of the route (m), comma-separated")  # fmt: skip
    parser.add_argument("--route-m", type=float, default=150.0, help="route length (m)")
    parser.add_argument(
        "--scenario", type=Path, help="fly this scenario file with each seed instead of the sweep"
    )
    parser.add_argument(
        "--family", type=family_file, metavar="FILE",
        help="fly this encounter family's first --variants encounters (each with its own "
        "seed) instead of the sweep",
    )  # fmt: skip
    parser.add_argument("--variants", type=int, default=50, help="with --family: how many")
    add_sweep_arguments(parser, "leader_changes", png=False)
    args = parser.parse_args(argv)
    if args.scenario is not None:
        return fly_scenario(args)
    if args.family is not None:
        return fly_family(args, args.family)
    base = apply_overrides(
        load_scenario(ROOT / "configs" / "scenarios" / "paper_v3.toml"), args.overrides
    )
    draws = [(n, r, v) for v in args.speeds for r in args.radii for n in args.offsets]
    seeds = range(1, args.seeds + 1)
    scenarios = {
        f"north={n:g} radius={r:g} speed={v:g} heading={args.heading_deg:g} seed={s}": encounter(
            base, n, r, v, args.route_m, s, args.heading_deg
        )
        for n, r, v in draws
        for s in seeds
    }
    t0 = time.perf_counter()
    runs = list(fly_keyed(scenarios, args.workers, args.store, args.scheduler).values())
    encounters = [
        {"north_m": n, "radius_m": r, "speed_m_s": v,
         "runs": runs[i * args.seeds : (i + 1) * args.seeds]}
        for i, (n, r, v) in enumerate(draws)
    ]  # fmt: skip
    rows = summarise(encounters)
    print_table(rows, args.seeds, args.heading_deg)
    print(f"{len(scenarios)} missions in {time.perf_counter() - t0:.0f} s wall")
    write_report(args.json, {"seeds": args.seeds, "route_m": args.route_m,
                             "heading_deg": args.heading_deg, "summary": rows,
                             "encounters": encounters})  # fmt: skip
    return 0


def fly_scenario(args: argparse.Namespace) -> int:
    """``--scenario``: the file's own encounter with seeds 1..``--seeds``."""
    base = apply_overrides(load_scenario(args.scenario), args.overrides)
    scenarios = {
        f"{base.name} seed={s}": base.with_method(seed=s) for s in range(1, args.seeds + 1)
    }
    t0 = time.perf_counter()
    runs = list(fly_keyed(scenarios, args.workers, args.store, args.scheduler).values())
    print(f"{'seed':>4} {'changes':>7} {'final leader':>12} {'mission s':>9} {'coll':>4}")
    for seed, r in enumerate(runs, start=1):
        leader = f"UAV{r['final_leader']}"
        print(f"{seed:>4} {r['leader_changes']:>7} {leader:>12} "
              f"{r['mission_time_s']:>9.2f} {r['collisions']:>4}")  # fmt: skip
    handed = sum(r["leader_changes"] > 0 for r in runs)
    times = [r["mission_time_s"] for r in runs]
    print(
        f"\n{base.name}: the apex changed hands in {handed} of {len(runs)} seeds; mission "
        f"{min(times):.1f}–{max(times):.1f} s; {sum(r['collisions'] for r in runs)} collisions; "
        f"{len(runs)} missions in {time.perf_counter() - t0:.0f} s wall"
    )
    write_report(args.json, {"scenario": str(args.scenario), "seeds": args.seeds,
                             "handed_over": handed, "runs": runs})  # fmt: skip
    return 0


def fly_family(args: argparse.Namespace, family: EncounterFamily) -> int:
    """``--family``: its first ``--variants`` encounters, each with its own seed."""
    drawn = draw_encounters(family, args.variants)
    scenarios = {
        f"{family.name}/{family.seed}/{i}": apply_overrides(s, args.overrides)
        for i, (s, _) in enumerate(drawn)
    }
    t0 = time.perf_counter()
    runs = list(fly_keyed(scenarios, args.workers, args.store, args.scheduler).values())
    print(f"{'drones':>6} {'encounters':>10} {'handed over':>11} {'to':>12} {'coll':>4}")
    by_size = []
    for n in family.sizes:
        mine = [r for (_, d), r in zip(drawn, runs, strict=True) if d["drones"] == n]
        changed = [r for r in mine if r["leader_changes"] > 0]
        takers = Counter(f"UAV{r['final_leader']}" for r in changed)
        collisions = sum(r["collisions"] for r in mine)
        row = {"drones": n, "encounters": len(mine), "handed_over": len(changed),
               "takers": dict(takers), "collisions": collisions}  # fmt: skip
        by_size.append(row)
        to = ", ".join(f"{k} {v}" for k, v in takers.most_common()) or "—"
        print(f"{n:>6} {len(mine):>10} {len(changed):>11} {to:>12} {row['collisions']:>4}")
    print(f"{len(runs)} missions in {time.perf_counter() - t0:.0f} s wall")
    write_report(args.json, {"family": msgspec.to_builtins(family), "by_size": by_size,
                             "encounters": [{**d, "run": r} for (_, d), r in
                                            zip(drawn, runs, strict=True)]})  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
