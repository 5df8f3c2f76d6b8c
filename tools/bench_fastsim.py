"""Fast-simulator speed: how many times faster than real time, and how cost grows with n.

    python -m tools.bench_fastsim [--json FILE] [--sizes 3 8 16 32 64] [--seconds 60]
                                  [--against REV]

Runs the whole ``paper_v8`` mission (obstacle included) and reports its real-time factor,
then flies the same scenario for a fixed simulated time with 3..64 drones (two-layer V) and
reports wall time per simulated second. Sizes run side by side in one process, so their
ratios are comparable even when absolute times on a shared machine are not.

``--against REV`` measures an earlier commit beside this tree in the same run: REV is checked
out into a temporary git worktree, and every case is flown by both trees in turn (each in a
process of its own, started from its tree, with this virtual environment), alternating which
goes first; the table gives both real-time factors and their ratio.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import msgspec

from flightsw.scenario_file import load_scenario
from sitl.fastsim import run_fast
from tools.benchlib import ROOT, write_report

CASE = """
import json, sys
import msgspec
from flightsw.scenario_file import load_scenario
from sitl.fastsim import run_fast
size, seconds = json.loads(sys.argv[1])
s = load_scenario("configs/scenarios/paper_v8.toml")
if size:
    s = msgspec.structs.replace(
        s, swarm=msgspec.structs.replace(s.swarm, size=size),
        mission=msgspec.structs.replace(s.mission, time_limit_s=seconds),
    )
m = run_fast(s).metrics
print(json.dumps([m.sim_time_s, m.sim_wall_s]))
"""
"""One case in a tree of its own: the whole ``paper_v8`` mission (size 0), or ``size``
drones for ``seconds`` simulated (only APIs every version of the simulator has)."""


def scenario_case(size: int, seconds: float):
    base = load_scenario(ROOT / "configs" / "scenarios" / "paper_v8.toml")
    if not size:
        return base
    swarm = msgspec.structs.replace(base.swarm, size=size)
    mission = msgspec.structs.replace(base.mission, time_limit_s=seconds)
    return msgspec.structs.replace(base, swarm=swarm, mission=mission)


def fly_in(tree: Path, size: int, seconds: float) -> tuple[float, float]:
    """(simulated s, wall s) of one case flown by the code in ``tree``."""
    out = subprocess.run(
        [sys.executable, "-c", CASE, json.dumps([size, seconds])],
        cwd=tree, check=True, capture_output=True, text=True,
    ).stdout  # fmt: skip
    sim_s, wall_s = json.loads(out.strip().splitlines()[-1])
    return float(sim_s), float(wall_s)


def against(rev: str, sizes: list[int], seconds: float, repeat: int) -> list[dict]:
    """Every case flown by REV's tree and this one in turn; the best of ``repeat`` each."""
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        other = Path(tmp) / "tree"
        subprocess.run(["git", "worktree", "add", "--detach", str(other), rev],
                       cwd=ROOT, check=True, capture_output=True)  # fmt: skip
        try:
            for size in [0, *sizes]:
                walls: dict[str, list[float]] = {"rev": [], "this": []}
                sim_s = 0.0
                for k in range(repeat):
                    order = [("rev", other), ("this", ROOT)]
                    for name, tree in order if k % 2 == 0 else order[::-1]:
                        sim_s, wall_s = fly_in(tree, size, seconds)
                        walls[name].append(wall_s)
                best = {name: min(w) for name, w in walls.items()}
                rows.append({
                    "case": "paper_v8 mission" if not size else f"{size} drones",
                    "drones": size or 8, "sim_s": sim_s,
                    "rev_realtime_factor": sim_s / best["rev"],
                    "this_realtime_factor": sim_s / best["this"],
                    "speedup": best["rev"] / best["this"],
                })  # fmt: skip
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(other)],
                           cwd=ROOT, check=False, capture_output=True)  # fmt: skip
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path, default=ROOT / "runs" / "bench_fastsim.json")
    parser.add_argument("--sizes", type=int, nargs="+", default=[3, 8, 16, 32, 64])
    parser.add_argument("--seconds", type=float, default=60.0, help="simulated s per size")
    parser.add_argument("--repeat", type=int, default=3, help="best of N for paper_v8")
    parser.add_argument("--against", metavar="REV", help="an earlier commit to measure beside")
    args = parser.parse_args(argv)

    if args.against is not None:
        rows = against(args.against, args.sizes, args.seconds, args.repeat)
        print(f"{'case':>16} {'sim s':>7} {args.against[:10]:>12} {'this':>8} {'speed-up':>8}")
        for r in rows:
            print(f"{r['case']:>16} {r['sim_s']:>7.1f} {r['rev_realtime_factor']:>11.1f}x "
                  f"{r['this_realtime_factor']:>7.1f}x {r['speedup']:>8.2f}")  # fmt: skip
        print(f"(real-time factors, best of {args.repeat} each, flown in turn)")
        write_report(args.json, {"against": args.against, "rows": rows})
        return 0

    base = scenario_case(0, args.seconds)
    full = [run_fast(base).metrics for _ in range(args.repeat)]
    best = max(full, key=lambda m: m.realtime_factor)
    print(f"paper_v8 full mission: {best.sim_time_s:.1f} s simulated in {best.sim_wall_s:.2f} s")
    print(f"  real-time factor {best.realtime_factor:.1f}x (best of {args.repeat}; "
          f"all: {', '.join(f'{m.realtime_factor:.1f}' for m in full)})")  # fmt: skip

    rows = []
    for n in args.sizes:
        m = run_fast(scenario_case(n, args.seconds)).metrics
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
