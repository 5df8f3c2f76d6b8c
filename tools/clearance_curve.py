"""Mission time against clearance: each method with its safety margin swept, so methods are
compared at equal safety.

    python -m tools.clearance_curve [--margins 1.0,2.0] [--conditions field] [--seeds 5]
                                    [--sizes 3,8] [--family FILE] [--workers 2] [--json FILE]
                                    [--png FILE]
                                    [--store FILE] [--set KEY=VALUE ...]

A method that passes an obstacle closer can be faster, so one mission-time figure per
method says little. Here every method flies at several settings of its own safety margin:
cpsr (and unique, which plans the same way) with the grid's tracking margin
(``method.cell_margin_m``: cell = √2 (``min_separation_m`` + it)) and the danger zone's width
in standard deviations of the track (``method.danger_k_sigma``) raised together; orca with
its radius margin (``method.orca_margin_m``) and time horizon
(``method.orca_time_horizon_s``). Each setting flies ``paper_v3`` and ``paper_v8`` (or, with
``--family``, an encounter family's encounters) over seeds, at each speed margin, against
its no-obstacle twin. Each point of the plot is one
setting: mean mission-time ratio against the mean of the per-flight minimum obstacle
clearance (whiskers: p10–p90 of each), one panel per swarm and speed margin; the JSON also
has the worst clearance, the closest pair and the collisions of every setting.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from flightsw.core.config import Scenario
from tools.benchlib import write_report
from tools.sweep import (
    add_family_argument,
    add_sweep_arguments,
    at_margin,
    costs,
    flown_cases,
    fly_keyed,
    fmt,
    spread,
)  # fmt: skip

SETTINGS: dict[str, list[dict[str, float]]] = {
    "cpsr": [
        {"cell_margin_m": 0.25, "danger_k_sigma": 0.5},
        {"cell_margin_m": 0.5, "danger_k_sigma": 1.0},
        {"cell_margin_m": 1.0, "danger_k_sigma": 2.0},
        {"cell_margin_m": 1.5, "danger_k_sigma": 3.0},
        {"cell_margin_m": 2.5, "danger_k_sigma": 4.0},
    ],
    "orca": [
        {"orca_margin_m": 0.0, "orca_time_horizon_s": 2.0},
        {"orca_margin_m": 0.25, "orca_time_horizon_s": 5.0},
        {"orca_margin_m": 1.0, "orca_time_horizon_s": 5.0},
        {"orca_margin_m": 2.0, "orca_time_horizon_s": 8.0},
        {"orca_margin_m": 3.5, "orca_time_horizon_s": 10.0},
    ],
}
"""Per method, its safety settings from the boldest to the most careful; the third cpsr and
the second orca setting are the shipped defaults."""
SETTINGS["unique"] = SETTINGS["cpsr"]


def setting_label(setting: dict[str, float]) -> str:
    return ",".join(f"{k}={v:g}" for k, v in setting.items())


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--margins", default="1.0,2.0", help="speed margins")
    parser.add_argument("--conditions", default="field")
    parser.add_argument("--seeds", type=int, default=5, help="seeds 1..N per setting")
    parser.add_argument("--sizes", default="3,8")
    parser.add_argument("--methods", default="cpsr,orca")
    add_family_argument(parser, "the settings")
    add_sweep_arguments(parser, "clearance_curve")
    args = parser.parse_args(argv)

    margins = [float(x) for x in args.margins.split(",")]
    conds = args.conditions.split(",")
    sizes = [int(x) for x in args.sizes.split(",")]
    methods = args.methods.split(",")
    seeds = list(range(1, args.seeds + 1))
    case = flown_cases(args.family, sizes, seeds, parser)

    flights: dict[str, Scenario] = {}
    groups = []
    for n in sizes:
        for margin in margins:
            for cond in conds:
                group = f"{n}/{margin:g}/{cond}"
                for seed in seeds:
                    free = at_margin(case(n, seed), margin, cond, seed, args.overrides)
                    flights[f"{group}/none/{seed}"] = free.without_obstacles()
                for method in methods:
                    for setting in SETTINGS[method]:
                        extra = [f"method.name={method}"]
                        extra += [f"method.{k}={v!r}" for k, v in setting.items()]
                        for seed in seeds:
                            key = f"{group}/{method}/{setting_label(setting)}/{seed}"
                            flights[key] = at_margin(
                                case(n, seed), margin, cond, seed, [*extra, *args.overrides]
                            )
                        groups.append((n, margin, cond, method, setting))
    wall0 = time.perf_counter()
    results = fly_keyed(flights, args.workers, args.store, args.scheduler)
    wall = time.perf_counter() - wall0

    points = []
    for n, margin, cond, method, setting in groups:
        group = f"{n}/{margin:g}/{cond}"
        runs = []
        for seed in seeds:
            flown = results[f"{group}/{method}/{setting_label(setting)}/{seed}"]
            runs.append({**flown, **costs(flown, results[f"{group}/none/{seed}"])})
        points.append({
            "drones": n, "margin": margin, "conditions": cond, "method": method,
            "setting": setting, "seeds": len(seeds),
            "ratio": spread(r["ratio"] for r in runs),
            "clearance_m": spread((r["min_obstacle_clearance_m"] for r in runs), "min"),
            "min_separation_m": spread((r["min_separation_m"] for r in runs), "min"),
            "extra_path_pct": spread(r["extra_path_pct"] for r in runs),
            "energy_ratio": spread(r["energy_ratio"] for r in runs),
            "collisions": sum(r["collisions"] for r in runs),
            "completed": sum(r["completed"] for r in runs),
        })  # fmt: skip
    print_points(points)
    print(f"\n{len(flights)} missions ({wall:.0f} s wall for those not stored)")
    plot_curves(points, args.png)
    write_report(args.json, {"points": points, "seeds": seeds, "overrides": args.overrides})
    return 0


def print_points(points: list[dict]) -> None:
    head = (
        f"{'swarm':<5} {'margin':>6} {'cond':<6} {'method':<7} {'setting':<40} {'mean×':>6} "
        f"{'p90×':>6} {'clr mean':>8} {'clr min':>7} {'sep min':>7} {'coll':>4}"
    )
    print(head)
    print("-" * len(head))
    for p in points:
        print(
            f"{p['drones']:<5} {p['margin']:>6g} {p['conditions']:<6} {p['method']:<7} "
            f"{setting_label(p['setting']):<40} {fmt(p['ratio']['mean']):>6} "
            f"{fmt(p['ratio']['p90']):>6} {fmt(p['clearance_m']['mean'], '.2f'):>8} "
            f"{fmt(p['clearance_m']['worst'], '.2f'):>7} "
            f"{fmt(p['min_separation_m']['worst'], '.2f'):>7} {p['collisions']:>4}"
        )
    print(
        "\n×: mission time / no-obstacle time (mean, p90 over seeds); clr: minimum obstacle "
        "clearance per flight (mean, worst; m); sep min: closest pair (m); coll: collisions."
    )


def plot_curves(points: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = sorted({(p["drones"], p["margin"], p["conditions"]) for p in points})
    fig, axes = plt.subplots(
        1,
        len(panels),
        figsize=(max(5.5, 4.2 * len(panels)), 4.0),
        squeeze=False,
        layout="constrained",
    )
    colours = {"cpsr": "#3b75af", "unique": "#d62728", "orca": "#2ca02c"}
    for ax, (n, margin, cond) in zip(axes[0], panels, strict=True):
        for method in colours:
            here = (n, margin, cond, method)
            pts = [
                p for p in points
                if (p["drones"], p["margin"], p["conditions"], p["method"]) == here
            ]  # fmt: skip
            pts = [p for p in pts if p["ratio"]["mean"] is not None]
            if not pts:
                continue
            x = [p["clearance_m"]["mean"] for p in pts]
            y = [p["ratio"]["mean"] for p in pts]
            xerr = [
                [p["clearance_m"]["mean"] - p["clearance_m"]["p10"] for p in pts],
                [p["clearance_m"]["p90"] - p["clearance_m"]["mean"] for p in pts],
            ]
            yerr = [
                [p["ratio"]["mean"] - p["ratio"]["p10"] for p in pts],
                [p["ratio"]["p90"] - p["ratio"]["mean"] for p in pts],
            ]
            ax.errorbar(
                x, y, xerr=xerr, yerr=yerr, fmt="o-", color=colours[method], label=method,
                capsize=2, linewidth=1.2, markersize=4, elinewidth=0.6,
            )  # fmt: skip
        ax.set_title(f"{n} drones, margin {margin:g}, {cond}", fontsize=9)
        ax.set_xlabel("minimum obstacle clearance (m)")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    axes[0][0].set_ylabel("mission time / no obstacle")
    fig.suptitle(
        "Mission time against clearance, each method's safety margin swept\n"
        "points: mean over seeds; whiskers: p10–p90", fontsize=9,
    )  # fmt: skip
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    print(f"wrote {path}")


if __name__ == "__main__":
    sys.exit(main())
