"""The 3-D avoidance grid against the level one, over the same encounters: mission time,
energy and the costs beside them, per speed margin and per kind of encounter.

    python -m tools.grid_3d [--variants 30] [--family configs/families/layered.toml]
                            [--margins 2.0,1.0] [--workers 2] [--set KEY=VALUE ...]
                            [--store FILE] [--json FILE]

Every encounter of the family (obstacles that span only some altitudes,
``configs/families/layered.toml``) flies without its obstacle, then with cpsr on the level
grid (``method.grid = "2d"``) and on the 3-D grid (``"3d"``), at each speed margin
(``max_speed_m_s`` = margin × cruise; at 1.0 ground lost is lost for good). An encounter is
``over`` when the 3-D grid's highest layer clears the obstacle's top by the separation and
the height-keeping margin, ``under`` when its lowest clears the underside, ``neither``
otherwise (only the level way round clears it). The table gives per margin, grid and kind
the mission-time and energy ratios to the no-obstacle flight (mean, p10, p90, worst), time
lost, extra path, closest obstacle clearance and collisions, and how often the 3-D grid was
faster, as fast or slower than the level one and spent less or more energy.
"""

from __future__ import annotations

import argparse
import sys
import time

import msgspec

from flightsw.core.avoidance import VerticalGrid, cell_size_m
from flightsw.core.config import Scenario
from flightsw.overrides import apply_overrides
from sitl.encounters import draw_encounters
from tools.benchlib import ROOT, write_report
from tools.sweep import add_sweep_arguments, costs, family_file, fly_keyed, fmt, spread

FAMILY = ROOT / "configs" / "families" / "layered.toml"
GRIDS = ("2d", "3d")
SAME_RATIO = 0.005
"""Mission-time ratios closer than this count as equal (a control tick on a 160 s flight)."""


def margins(text: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: want margins like 2.0,1.0") from None
    if not values or min(values) < 1.0:
        raise argparse.ArgumentTypeError(f"{text!r}: a margin is max speed / cruise, >= 1.0")
    return values


def kind(scenario: Scenario) -> str:
    """``over``, ``under`` or ``neither``: which way the 3-D grid's layers leave room past
    the encounter's first obstacle (separation and height-keeping margin included)."""
    band = scenario.obstacles[0].altitude_band_m
    if band is None:
        return "neither"
    cell = cell_size_m(scenario.swarm.min_separation_m, scenario.method.cell_margin_m)
    vertical = VerticalGrid(
        formation_alt_m=scenario.mission.altitude_m,
        drones_up_m=(),
        band_m=(scenario.method.altitude_band_m[0], scenario.method.altitude_band_m[1]),
        margin_m=scenario.method.cell_margin_m,
    )
    low, high = vertical.layers(cell)
    reach = scenario.swarm.min_separation_m + vertical.margin_m
    alt = scenario.mission.altitude_m
    if alt + high * cell > band[1] + reach:
        return "over"
    if alt + low * cell < band[0] - reach:
        return "under"
    return "neither"


def summarise(rows: list[dict], margin_values: tuple[float, ...]) -> list[dict]:
    """Per margin and kind (and all kinds): each grid's spreads and the pairwise counts."""
    out = []
    for margin in margin_values:
        at = [r for r in rows if r["margin"] == margin]
        for which in ("all", "over", "under", "neither"):
            group = at if which == "all" else [r for r in at if r["kind"] == which]
            if not group:
                continue
            entry: dict = {"margin": margin, "kind": which, "encounters": len(group)}
            for grid in GRIDS:
                runs = [r[grid] for r in group]
                entry[grid] = {
                    "ratio": spread(r["ratio"] for r in runs),
                    "energy_ratio": spread(r["energy_ratio"] for r in runs),
                    "time_lost_s": spread(r["time_lost_s"] for r in runs),
                    "extra_path_m": spread(r["extra_path_m"] for r in runs),
                    "clearance_m": spread(
                        (r["min_obstacle_clearance_m"] for r in runs), worst="min"
                    ),
                    "collisions": sum(r["collisions"] for r in runs),
                    "completed": sum(bool(r["completed"]) for r in runs),
                }
            pairs = [(r["2d"], r["3d"]) for r in group]
            known = [(a, b) for a, b in pairs if a["ratio"] is not None and b["ratio"] is not None]
            entry["3d_faster"] = sum(b["ratio"] < a["ratio"] - SAME_RATIO for a, b in known)
            entry["3d_slower"] = sum(b["ratio"] > a["ratio"] + SAME_RATIO for a, b in known)
            entry["3d_as_fast"] = len(known) - entry["3d_faster"] - entry["3d_slower"]
            entry["3d_less_energy"] = sum(
                b["energy_ratio"] < a["energy_ratio"] for a, b in pairs
            )  # fmt: skip
            out.append(entry)
    return out


def print_table(summary: list[dict]) -> None:
    head = (
        f"{'margin':>6} {'kind':>7} {'n':>3} {'grid':>4}  {'time × mean (p10-p90, worst)':<29}"
        f"{'energy × (worst)':<17}{'lost s':>7} {'path +m':>7} {'clear m':>7} {'coll':>4}"
    )
    print(head)
    print("-" * len(head))
    for e in summary:
        for grid in GRIDS:
            g = e[grid]
            r, en = g["ratio"], g["energy_ratio"]
            ratio = f"{fmt(r['mean'])} ({fmt(r['p10'])}-{fmt(r['p90'])}, {fmt(r['worst'])})"
            energy = f"{fmt(en['mean'])} ({fmt(en['worst'])})"
            print(
                f"{e['margin']:>6.2f} {e['kind']:>7} {e['encounters']:>3} {grid:>4}  "
                f"{ratio:<29}{energy:<17}{fmt(g['time_lost_s']['mean'], '.1f'):>7} "
                f"{fmt(g['extra_path_m']['mean'], '.1f'):>7} "
                f"{fmt(g['clearance_m']['worst'], '.2f'):>7} {g['collisions']:>4}"
            )
        print(
            f"{'':>24}3-D faster {e['3d_faster']}, as fast {e['3d_as_fast']}, slower "
            f"{e['3d_slower']}; less energy in {e['3d_less_energy']} of {e['encounters']}"
        )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variants", type=int, default=30)
    parser.add_argument(
        "--family", type=family_file, default=str(FAMILY), metavar="FILE",
        help="how the encounters are drawn (default: configs/families/layered.toml)",
    )  # fmt: skip
    parser.add_argument(
        "--margins", type=margins, default=(2.0, 1.0), metavar="M,M,...",
        help="speed margins, max speed / cruise (default: 2.0,1.0)",
    )  # fmt: skip
    add_sweep_arguments(parser, "grid_3d", png=False)
    args = parser.parse_args(argv)

    made = draw_encounters(args.family, args.variants)
    overrides = list(args.overrides)
    tag = f"{args.family.name}/{args.family.seed}/{'|'.join(overrides)}"
    flights = {}
    for i, (scenario, _) in enumerate(made):
        for margin in args.margins:
            speed = margin * scenario.swarm.cruise_speed_m_s
            flown = apply_overrides(
                scenario.with_method("cpsr"), [f"swarm.max_speed_m_s={speed!r}", *overrides]
            )
            key = f"{tag}/{i}/{margin:g}"
            flights[f"{key}/none"] = flown.without_obstacles()
            for grid in GRIDS:
                flights[f"{key}/{grid}"] = apply_overrides(flown, [f"method.grid={grid}"])
    wall0 = time.perf_counter()
    results = fly_keyed(flights, args.workers, args.store, args.scheduler)
    wall = time.perf_counter() - wall0

    rows = []
    for i, (scenario, draw) in enumerate(made):
        for margin in args.margins:
            key = f"{tag}/{i}/{margin:g}"
            free = results[f"{key}/none"]
            row = {**draw, "margin": margin, "kind": kind(scenario), "no_obstacle": free}
            for grid in GRIDS:
                row[grid] = {**results[f"{key}/{grid}"], **costs(results[f"{key}/{grid}"], free)}
            rows.append(row)
    summary = summarise(rows, args.margins)
    print_table(summary)
    print(f"{len(flights)} missions in {wall:.1f} s wall on {args.workers} worker(s)")
    write_report(
        args.json,
        {
            "family": msgspec.to_builtins(args.family), "margins": list(args.margins),
            "overrides": overrides, "wall_s": wall, "summary": summary, "encounters": rows,
        },
    )  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
