"""Fast-simulator speed: how many times faster than real time, and how cost grows with n.

    python -m tools.bench_fastsim [--json FILE] [--sizes 3 8 16 32 64] [--seconds 60]

Runs the whole ``paper_v8`` mission (obstacle included) and reports its real-time factor,
then flies the same scenario for a fixed simulated time with 3..64 drones (two-layer V) and
reports wall time per simulated second. Sizes run side by side in one process, so their
ratios are comparable even when absolute times on a shared machine are not.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import msgspec

from flightsw.scenario_file import load_scenario
from sitl.fastsim import run_fast
from tools.benchlib import ROOT, write_report


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path, default=ROOT / "runs" / "bench_fastsim.json")
    parser.add_argument("--sizes", type=int, nargs="+", default=[3, 8, 16, 32, 64])
    parser.add_argument("--seconds", type=float, default=60.0, help="simulated s per size")
    parser.add_argument("--repeat", type=int, default=3, help="best of N for paper_v8")
    args = parser.parse_args(argv)

    base = load_scenario(ROOT / "configs" / "scenarios" / "paper_v8.toml")
    full = [run_fast(base).metrics for _ in range(args.repeat)]
    best = max(full, key=lambda m: m.realtime_factor)
    print(f"paper_v8 full mission: {best.sim_time_s:.1f} s simulated in {best.sim_wall_s:.2f} s")
    print(f"  real-time factor {best.realtime_factor:.1f}x (best of {args.repeat}; "
          f"all: {', '.join(f'{m.realtime_factor:.1f}' for m in full)})")  # fmt: skip

    rows = []
    for n in args.sizes:
        swarm = msgspec.structs.replace(base.swarm, size=n)
        mission = msgspec.structs.replace(base.mission, time_limit_s=args.seconds)
        scenario = msgspec.structs.replace(base, swarm=swarm, mission=mission)
        m = run_fast(scenario).metrics
        rows.append({
            "drones": n,
            "sim_s": m.sim_time_s,
            "wall_s": m.sim_wall_s,
            "wall_ms_per_sim_s": 1000.0 * m.sim_wall_s / m.sim_time_s,
            "realtime_factor": m.realtime_factor,
        })  # fmt: skip
    base_cost = rows[0]["wall_ms_per_sim_s"]
    print()
    print(
        f"{'drones':>6} {'sim s':>7} {'wall s':>7} {'ms/sim-s':>9} {'x real':>7} {'cost ratio':>10}"
    )
    for r in rows:
        r["cost_ratio_to_first"] = r["wall_ms_per_sim_s"] / base_cost
        print(f"{r['drones']:>6} {r['sim_s']:>7.1f} {r['wall_s']:>7.2f} "
              f"{r['wall_ms_per_sim_s']:>9.1f} {r['realtime_factor']:>7.1f} "
              f"{r['cost_ratio_to_first']:>10.2f}")  # fmt: skip
    report = {
        "paper_v8": {
            "realtime_factor_best": best.realtime_factor,
            "realtime_factors": [m.realtime_factor for m in full],
            "sim_time_s": best.sim_time_s,
        },
        "scaling": rows,
    }
    write_report(args.json, report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
