"""The paper's mission-time comparison, reproduced in the fast simulator beside its numbers,
at several speed margins, in ideal and field conditions, over seeds.

    python -m tools.paper_table [--margins 2.0,1.25,1.1,1.0] [--conditions ideal,field]
                                [--seeds 10] [--sizes 3,8] [--family FILE | --scenario FILE]
                                [--set KEY=VALUE ...]
                                [--workers 2] [--json FILE] [--png FILE] [--store FILE]

For each swarm (``paper_v3``, ``paper_v8``), speed margin (``max_speed_m_s`` = margin ×
``cruise_speed_m_s``; at 1.0 ground lost is lost for good) and conditions preset, every seed
flies the mission without the obstacle (the lower bound) and with cpsr (λ = 0, optimal
assignment), cpsr with TPS-RPM (λ = 0.5), the dedicated-leader baseline (unique) and the
reactive ORCA baseline. Each row gives the mission-time ratio to the no-obstacle flight of
the same seed (mean, p10, p90, worst) beside the paper's (Fig. "Time for mission
completion": 3-CPSR 181 s, 8-CPSR 198 s, Unique 213 s over 166 s), and the costs: time lost
at the goal, extra path per drone, peak speed, time above cruise, energy ratio, re-formation
time from ground truth beside the paper's 56 s / 85 s (and as the vehicles report it),
clearances, collisions over all seeds and leader hand-overs. Flights are stored as they
finish (``--store``, JSON lines): run it again and only missing flights are flown. Writes the
rows as JSON and a bar chart with p10–p90 error bars. With ``--family FILE`` the rows fly
an encounter family's encounters instead (``configs/families/``; seed N is its encounter
N - 1), so the table compares the methods over the same encounters as the variants sweep.
With ``--scenario FILE`` they fly that scenario (its own swarm and obstacles) with each seed.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import msgspec

from flightsw.core.config import Scenario
from flightsw.scenario_file import load_scenario
from tools.benchlib import write_report
from tools.sweep import (
    add_family_argument,
    add_sweep_arguments,
    at_margin,
    cost_spreads,
    costs,
    flown_cases,
    fly_keyed,
    fmt,
    spread,
)  # fmt: skip

PAPER_RATIO = {"CPSR": {3: 181.0 / 166.0, 8: 198.0 / 166.0}, "Unique": {3: 213.0 / 166.0}}
"""The paper's mission times over its no-obstacle 166 s (its "Unique" is the 3-drone swarm)."""
PAPER_REFORM_S = {3: 56.0, 8: 85.0}
"""The paper's re-formation times after detection, by swarm size."""
TPS_LAMBDA = 0.5
"""The TPS regulariser of the λ > 0 row (dimensionless, ``flightsw/core/tps.py``)."""
ROWS = {
    "No obstacle": ("cpsr", 0.0, False),
    "CPSR": ("cpsr", 0.0, True),
    "CPSR-TPS": ("cpsr", TPS_LAMBDA, True),
    "Unique": ("unique", 0.0, True),
    "ORCA": ("orca", 0.0, True),
}
"""Row label: (method, λ, obstacle)."""


@dataclass(frozen=True)
class Cell:
    """One row of the table: a swarm, a margin, conditions and a method, over seeds."""

    drones: int
    margin: float
    conditions: str
    row: str

    @property
    def label(self) -> str:
        return f"{self.drones}-{self.row}"

    def key(self, seed: int) -> str:
        return f"{self.drones}/{self.margin:g}/{self.conditions}/{self.row}/{seed}"


def scenario_for(base: Scenario, cell: Cell, seed: int, overrides: list[str]) -> Scenario:
    method, lam, obstacle = ROWS[cell.row]
    extra = [f"method.name={method}", f"method.lambda={lam!r}", *overrides]
    s = at_margin(base, cell.margin, cell.conditions, seed, extra)
    return s if obstacle else s.without_obstacles()


def _the_scenario(base: Scenario) -> Callable[[int, int], Scenario]:
    """(swarm size, seed) -> ``base``: every case flies the one scenario."""
    return lambda n, seed: base


def summarise(cell: Cell, flights: dict[str, dict], seeds: list[int], paper: bool = True) -> dict:
    """``cell`` over ``seeds``; ``paper``: its cases are the paper's (give its numbers)."""
    free = Cell(cell.drones, cell.margin, cell.conditions, "No obstacle")
    per_seed = []
    for seed in seeds:
        m = flights[cell.key(seed)]
        per_seed.append({**m, **costs(m, flights[free.key(seed)])})

    def col(name: str, worst: str = "max") -> dict:
        return spread((r[name] for r in per_seed), worst)

    method = cell.row.split("-")[0]
    return {
        "case": cell.label,
        "drones": cell.drones,
        "margin": cell.margin,
        "conditions": cell.conditions,
        "row": cell.row,
        "seeds": len(seeds),
        "completed": sum(r["completed"] for r in per_seed),
        "paper_ratio": PAPER_RATIO.get(method, {}).get(cell.drones) if paper else None,
        "paper_reform_s": (
            PAPER_REFORM_S.get(cell.drones) if paper and cell.row != "No obstacle" else None
        ),
        "mission_time_s": col("mission_time_s"),
        "ratio": col("ratio"),
        **cost_spreads(per_seed),
        "reform_time_s": col("reform_time_s"),
        "reform_reported_s": col("reform_reported_s"),
        "formation_disturbed": sum(bool(r["formation_disturbed"]) for r in per_seed),
        "min_obstacle_clearance_m": col("min_obstacle_clearance_m", "min"),
        "min_separation_m": col("min_separation_m", "min"),
        "collisions": sum(r["collisions"] for r in per_seed),
        "handovers": sum(r["leader_changes"] > 0 for r in per_seed),
        "safety_interventions": col("safety_interventions"),
        "plans_made": col("plans_made"),
        "per_seed": per_seed,
    }


def print_table(rows: list[dict]) -> None:
    head = (
        f"{'case':<15} {'paper×':>6} {'mean×':>6} {'p10':>6} {'p90':>6} {'worst':>6} "
        f"{'lost s':>6} {'+path m':>7} {'+path%':>6} {'peak':>5} {'>cruise':>7} "
        f"{'energy×':>7} {'reform':>6} {'rep.':>6} {'clr min':>7} {'sep min':>7} "
        f"{'coll':>4} {'hand':>4}"
    )
    group = None
    for r in rows:
        if (r["margin"], r["conditions"]) != group:
            group = (r["margin"], r["conditions"])
            print(f"\nmargin {r['margin']:g}, {r['conditions']} conditions, {r['seeds']} seeds")
            print(head)
            print("-" * len(head))
        ratio = r["ratio"]
        print(
            f"{r['case']:<15} {fmt(r['paper_ratio']):>6} {fmt(ratio['mean']):>6} "
            f"{fmt(ratio['p10']):>6} {fmt(ratio['p90']):>6} {fmt(ratio['worst']):>6} "
            f"{fmt(r['time_lost_s']['mean'], '.1f'):>6} "
            f"{fmt(r['extra_path_m']['mean'], '.1f'):>7} "
            f"{fmt(r['extra_path_pct']['mean'], '.1f'):>6} "
            f"{fmt(r['peak_speed_m_s']['mean'], '.2f'):>5} "
            f"{fmt(r['time_above_cruise_s']['mean'], '.1f'):>7} "
            f"{fmt(r['energy_ratio']['mean']):>7} {fmt(r['reform_time_s']['mean'], '.1f'):>6} "
            f"{fmt(r['reform_reported_s']['mean'], '.1f'):>6} "
            f"{fmt(r['min_obstacle_clearance_m']['worst'], '.2f'):>7} "
            f"{fmt(r['min_separation_m']['worst'], '.2f'):>7} {r['collisions']:>4} "
            f"{r['handovers']:>4}"
        )
    print(
        "\n×: mission time / no-obstacle time of the same swarm, margin, conditions and seed "
        "(mean, p10, p90, worst); lost s: time lost at the goal; +path: extra path per drone "
        "over the no-obstacle flight (m, %); peak: peak speed (m/s); >cruise: time per drone "
        "above cruise (s); energy×: energy / no-obstacle energy; reform: first detection "
        "until every vehicle is within 1 m of its slot and the true d_rms is under 1 m (mean "
        "s; paper: 56 s with 3 drones, 85 s with 8); rep.: the same as the vehicles report "
        "it; clr min, sep min: worst obstacle clearance and separation over the seeds (m); "
        "coll: collisions over all seeds; hand: seeds in which the apex changed hands."
    )


def plot_bars(rows: list[dict], path: Path) -> None:
    """Mean mission-time ratio per row with p10–p90 error bars, one panel per margin and
    conditions, the paper's ratios beside them (its Figure "Time for mission completion")."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    groups = sorted({(r["margin"], r["conditions"]) for r in rows}, key=lambda g: (-g[0], g[1]))
    conds = sorted({c for _, c in groups}, key=lambda c: (c != "ideal", c))
    margins = sorted({m for m, _ in groups}, reverse=True)
    fig, axes = plt.subplots(
        len(conds), len(margins), figsize=(max(5.5, 3.6 * len(margins)), 3.4 * len(conds)),
        squeeze=False, sharey=True, layout="constrained",
    )  # fmt: skip
    colours = {"CPSR": "#3b75af", "CPSR-TPS": "#7fb0dd", "Unique": "#d62728", "ORCA": "#2ca02c"}
    for (margin, cond), ax in (((m, c), axes[conds.index(c)][margins.index(m)]) for m, c in groups):
        cells = [r for r in rows if (r["margin"], r["conditions"]) == (margin, cond)]
        cells = [r for r in cells if r["row"] != "No obstacle"]
        x = np.arange(len(cells))
        mean = np.array(
            [np.nan if r["ratio"]["mean"] is None else r["ratio"]["mean"] for r in cells]
        )
        lo = np.array([np.nan if r["ratio"]["p10"] is None else r["ratio"]["p10"] for r in cells])
        hi = np.array([np.nan if r["ratio"]["p90"] is None else r["ratio"]["p90"] for r in cells])
        ax.bar(
            x, mean - 1.0, 0.7, bottom=1.0, yerr=[mean - lo, hi - mean], capsize=3,
            color=[colours[r["row"]] for r in cells], edgecolor="k", linewidth=0.5,
        )  # fmt: skip
        for xi, r, m, h in zip(x, cells, mean, hi, strict=True):
            if not np.isnan(m):  # the value over its bar: a ratio of 1.000 has no bar to see
                top = max(m, h) if not np.isnan(h) else m
                # Time alone would hide a flight that bought it with a collision.
                hit = f", {r['collisions']} coll" if r["collisions"] else ""
                ax.text(xi, top + 0.004, f"{m:.3f}{hit}", ha="center", va="bottom", fontsize=6,
                        rotation=90, color="firebrick" if hit else "k")  # fmt: skip
            if r["paper_ratio"] is not None:
                ax.plot([xi - 0.35, xi + 0.35], [r["paper_ratio"]] * 2, "k--", linewidth=1)
        ax.set_xticks(x, [r["case"] for r in cells], rotation=60, fontsize=7)
        ax.set_title(f"margin {margin:g}, {cond}", fontsize=9)
        ax.axhline(1.0, color="k", linewidth=0.5)
        ax.grid(True, axis="y", alpha=0.3)
    for ax in axes[:, 0]:
        ax.set_ylabel("mission time / no obstacle")
    # Room above the tallest bar for its rotated value label.
    tops = [r["ratio"][k] for r in rows for k in ("mean", "p90") if r["ratio"][k] is not None]
    tops += [r["paper_ratio"] for r in rows if r["paper_ratio"] is not None]
    if tops:
        axes[0][0].set_ylim(top=1.0 + 1.15 * (max(tops) - 1.0) + 0.03)
    paper = "; dashed: the paper" if any(r["paper_ratio"] is not None for r in rows) else ""
    fig.suptitle(
        f"Time for mission completion\nbars: mean over seeds, whiskers p10–p90{paper}"
        "\nred: collisions over the seeds",
        fontsize=9,
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    print(f"wrote {path}")


def _floats(text: str) -> list[float]:
    return [float(x) for x in text.split(",") if x.strip()]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--margins", type=_floats, default=[2.0, 1.25, 1.1, 1.0])
    parser.add_argument("--conditions", default="ideal,field")
    parser.add_argument("--seeds", type=int, default=10, help="seeds 1..N per row")
    parser.add_argument(
        "--sizes", default="3,8",
        help="swarm sizes: 3 (paper_v3), 8 (paper_v8); with --family any, 1 to 64",
    )  # fmt: skip
    add_family_argument(parser, "the rows")
    parser.add_argument(
        "--scenario", type=Path, metavar="FILE",
        help="fly the rows over this scenario (its own swarm) instead of the paper scenarios",
    )  # fmt: skip
    parser.add_argument("--rows", default=",".join(ROWS), help="rows to fly")
    parser.add_argument(
        "--skip", default="", help="cases not to fly, e.g. 8-CPSR-TPS (comma-separated)"
    )
    add_sweep_arguments(parser, "paper_table")
    args = parser.parse_args(argv)

    seeds = list(range(1, args.seeds + 1))
    sizes = [int(x) for x in args.sizes.split(",")]
    rows = ["No obstacle", *(r for r in args.rows.split(",") if r and r != "No obstacle")]
    if args.scenario is not None:
        if args.family is not None:
            parser.error("--scenario and --family: give one")
        base = load_scenario(args.scenario)
        sizes = [base.swarm.size]
        case = _the_scenario(base)
    else:
        case = flown_cases(args.family, sizes, seeds, parser)
    cells = [
        Cell(n, margin, cond, row)
        for margin in args.margins
        for cond in args.conditions.split(",")
        for n in sizes
        for row in rows
        if f"{n}-{row}" not in args.skip.split(",")
    ]
    flights = {
        c.key(seed): scenario_for(case(c.drones, seed), c, seed, args.overrides)
        for c in cells
        for seed in seeds
    }
    wall0 = time.perf_counter()
    results = fly_keyed(flights, args.workers, args.store, args.scheduler)
    wall = time.perf_counter() - wall0
    paper = args.family is None and args.scenario is None
    table = [summarise(c, results, seeds, paper=paper) for c in cells]
    print_table(table)
    print(
        f"\n{len(flights)} missions ({wall:.0f} s wall for those not stored) "
        f"on {args.workers} worker(s)"
    )
    plot_bars(table, args.png)
    report = {"rows": table, "seeds": seeds, "overrides": args.overrides, "tps_lambda": TPS_LAMBDA,
              "family": msgspec.to_builtins(args.family),
              "scenario": None if args.scenario is None else str(args.scenario)}  # fmt: skip
    write_report(args.json, {**report, "wall_s": wall, "workers": args.workers})
    return 0


if __name__ == "__main__":
    sys.exit(main())
