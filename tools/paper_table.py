"""The paper's mission-time comparison, reproduced in the fast simulator beside its numbers.

    python tools/paper_table.py [--json FILE] [--png FILE] [--workers 2]

Flies ``paper_v3`` and ``paper_v8`` without the obstacle (the lower bound), with the planned
method (cpsr), the unique-leader baseline and the reactive ORCA baseline, and prints our
mission times and their ratios to the no-obstacle time of the same swarm beside the paper's
(Fig. "Time for mission completion": No obstacle 166 s, 3-CPSR 181 s, 8-CPSR 198 s, Unique
213 s), the paper's re-formation times after detection (56 s with 3 drones, 85 s with 8)
beside ours, and the safety figures. Writes the rows as JSON and a bar chart like the
paper's figure. Independent missions run side by side in a process pool.
"""

from __future__ import annotations

import argparse
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from benchlib import ROOT, write_report

from flightsw.core.config import MethodName, Scenario
from flightsw.scenario_file import load_scenario
from sitl.fastsim import run_fast

PAPER_TIME_S = {
    "3-No obstacle": 166.0, "8-No obstacle": 166.0, "3-CPSR": 181.0, "8-CPSR": 198.0,
    "3-Unique": 213.0,
}  # fmt: skip
"""The paper's mission times: one no-obstacle time for the route (its ratio denominator
for both swarms); its "Unique" is the 3-drone swarm."""
PAPER_REFORM_S = {3: 56.0, 8: 85.0}
"""The paper's re-formation times after detection, by swarm size."""

KEPT = (
    "method", "drones", "completed", "mission_time_s", "ideal_time_s", "depart_time_s",
    "reform_time_s", "collisions", "separation_violations", "obstacle_violations",
    "min_separation_m", "min_obstacle_clearance_m", "safety_interventions", "leader_changes",
    "first_detection_s", "threat_s", "highest_disturbance_s", "plan_epochs",
    "plan_disagreements", "sim_time_s", "sim_wall_s",
)  # fmt: skip
"""The metrics a comparison row keeps (the full set is ``SimMetrics``)."""


@dataclass(frozen=True)
class Case:
    label: str
    scenario: Scenario
    baseline: str
    """Label of the no-obstacle case whose time is this case's ratio denominator."""


def fly(scenario: Scenario) -> dict:
    """One mission in the fast simulator: the kept metrics, plus the planner's work."""
    m = run_fast(scenario).metrics
    row = {k: v for k, v in m.to_json_dict().items() if k in KEPT}
    row["plans_made"] = len(m.plan_latency_ms)
    return row


def fly_all(scenarios: list[Scenario], workers: int) -> list[dict]:
    """Every mission, ``workers`` at a time, in the order given."""
    if workers <= 1:
        return [fly(s) for s in scenarios]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(fly, scenarios))


def variant(scenario: Scenario, method: MethodName, obstacle: bool) -> Scenario:
    s = scenario.with_method(method)
    return s if obstacle else s.without_obstacles()


def paper_cases() -> list[Case]:
    v3 = load_scenario(ROOT / "configs" / "scenarios" / "paper_v3.toml")
    v8 = load_scenario(ROOT / "configs" / "scenarios" / "paper_v8.toml")
    cases = [
        Case("3-No obstacle", variant(v3, "cpsr", False), "3-No obstacle"),
        Case("8-No obstacle", variant(v8, "cpsr", False), "8-No obstacle"),
    ]
    for method, name in (("cpsr", "CPSR"), ("unique", "Unique"), ("orca", "ORCA")):
        cases.append(Case(f"3-{name}", variant(v3, method, True), "3-No obstacle"))
        cases.append(Case(f"8-{name}", variant(v8, method, True), "8-No obstacle"))
    return cases


def _f(v, spec: str = ".1f") -> str:
    return "—" if v is None else format(v, spec)


def table_rows(cases: list[Case], results: list[dict]) -> list[dict]:
    by_label = dict(zip((c.label for c in cases), results, strict=True))
    paper_base = PAPER_TIME_S["3-No obstacle"]
    rows = []
    for case, r in zip(cases, results, strict=True):
        base = by_label[case.baseline]["mission_time_s"]
        ours = r["mission_time_s"]
        paper = PAPER_TIME_S.get(case.label)
        rows.append({
            "case": case.label,
            "scenario": case.scenario.name,
            "paper_time_s": paper,
            "paper_ratio": None if paper is None else paper / paper_base,
            "ratio": None if ours is None or base is None else ours / base,
            "paper_reform_s": PAPER_REFORM_S.get(r["drones"]) if case.scenario.obstacles
            else None,
            **r,
        })  # fmt: skip
    return rows


def print_table(rows: list[dict]) -> None:
    head = (
        f"{'case':<14} {'paper s':>7} {'ours s':>7} {'paper ×':>7} {'ours ×':>7} "
        f"{'p.reform':>8} {'reform':>7} {'coll':>4} {'min sep':>7} {'obs clr':>7} "
        f"{'safety':>6} {'leader':>6} {'plans':>5} {'wall s':>6}"
    )
    print(head)
    print("-" * len(head))
    for r in rows:
        print(
            f"{r['case']:<14} {_f(r['paper_time_s']):>7} {_f(r['mission_time_s']):>7} "
            f"{_f(r['paper_ratio'], '.3f'):>7} {_f(r['ratio'], '.3f'):>7} "
            f"{_f(r['paper_reform_s']):>8} {_f(r['reform_time_s']):>7} {r['collisions']:>4} "
            f"{_f(r['min_separation_m'], '.2f'):>7} "
            f"{_f(r['min_obstacle_clearance_m'], '.2f'):>7} {r['safety_interventions']:>6} "
            f"{r['leader_changes']:>6} {r['plans_made']:>5} {r['sim_wall_s']:>6.1f}"
        )
    print(
        "\npaper ×, ours ×: mission time / no-obstacle time of the same swarm; reform: first "
        "detection until every vehicle is back in its slot (— : no re-formation phase); coll: "
        "pairs closer than min_separation_m (drones or drone-obstacle edge); min sep, obs clr "
        "in m; safety: safety-filter interventions; leader: leader changes; plans: plans made."
    )


def plot_bars(rows: list[dict], path: Path) -> None:
    """Mission time per case, ours beside the paper's where it has one (its Figure "Time
    for mission completion")."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    labels = [r["case"] for r in rows]
    ours = [r["mission_time_s"] if r["mission_time_s"] is not None else np.nan for r in rows]
    paper = [r["paper_time_s"] if r["paper_time_s"] is not None else np.nan for r in rows]
    x = np.arange(len(rows))
    fig, ax = plt.subplots(figsize=(10, 4.8), layout="constrained")
    bars_p = ax.bar(x - 0.2, paper, 0.4, label="paper", color="#bbbbbb", edgecolor="k")
    bars_o = ax.bar(x + 0.2, ours, 0.4, label="flightsw (fast simulator)", color="#3b75af")
    ax.bar_label(bars_p, fmt="%.0f", fontsize=8, padding=2)
    ax.bar_label(bars_o, fmt="%.0f", fontsize=8, padding=2)
    ax.set_xticks(x, labels, rotation=20)
    ax.set_xlabel("scenario (drones-method)")
    ax.set_ylabel("time for mission completion (s)")
    ax.set_ylim(0, 1.15 * np.nanmax([*ours, *paper]))
    ax.set_title("Time for mission completion")
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(loc="upper left")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    print(f"wrote {path}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path, default=ROOT / "runs" / "paper_table.json")
    parser.add_argument("--png", type=Path, default=ROOT / "runs" / "paper_table.png")
    parser.add_argument("--workers", type=int, default=2, help="missions flown at once")
    args = parser.parse_args(argv)

    cases = paper_cases()
    wall0 = time.perf_counter()
    results = fly_all([c.scenario for c in cases], args.workers)
    wall = time.perf_counter() - wall0
    rows = table_rows(cases, results)
    print_table(rows)
    print(f"\n{len(cases)} missions in {wall:.1f} s wall on {args.workers} worker(s)")
    plot_bars(rows, args.png)
    write_report(args.json, {"rows": rows, "wall_s": wall, "workers": args.workers})
    return 0


if __name__ == "__main__":
    sys.exit(main())
