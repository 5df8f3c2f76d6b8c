"""The GA of this tree against the GA of an earlier commit, side by side in one run.

    python -m tools.bench_ga_against REV [--cases 10] [--seeds 5] [--json FILE]

REV's ``flightsw/core/ga.py`` and ``flightsw/core/avoidance.py`` are loaded from git as
modules of their own; both GAs plan the same random encounters (``bench_avoidance``'s, with
the same seeds), alternating which goes first.

1. Quality, for 5, 8 and 16 drones: each GA's cost over ``--seeds`` seeds against the best
   plan known, the best of both GAs' runs and two long runs of each (200 x 150): mean and
   worst gap, and how often within 1 % of it.
2. Latency of ``evolve`` (no wall budget), p50 / p99, for 3, 8, 16 and 32 drones, and the
   ratio of the p50s.
"""

from __future__ import annotations

import argparse
import importlib.util
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from types import ModuleType

import numpy as np

from flightsw.core import ga as this_ga
from tools.bench_avoidance import LONG_RUN, _problem, random_request, relative_gap
from tools.benchlib import ROOT, write_report

LONG_BUDGET = {k: getattr(LONG_RUN, k) for k in ("population", "generations", "patience")}
"""``bench_avoidance``'s long runs, in fields both GAs have."""


def load_ga(rev: str, into: Path) -> ModuleType:
    """REV's GA, importing REV's avoidance module in place of this tree's."""
    for name in ("ga", "avoidance"):
        text = subprocess.run(
            ["git", "show", f"{rev}:flightsw/core/{name}.py"],
            cwd=ROOT, check=True, capture_output=True, text=True,
        ).stdout  # fmt: skip
        text = text.replace("from flightsw.core.avoidance import", "from _rev_avoidance import")
        (into / f"_rev_{name}.py").write_text(text)
    sys.path.insert(0, str(into))
    spec = importlib.util.spec_from_file_location("_rev_ga", into / "_rev_ga.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["_rev_ga"] = module
    spec.loader.exec_module(module)
    return module


def _gap_stats(costs: list[float], best: list[float], seeds: int) -> dict:
    bests = np.repeat(best, seeds)
    gaps = np.array([relative_gap(c, b) for c, b in zip(costs, bests, strict=True)])
    return {"mean_gap": float(gaps.mean()), "worst_gap": float(gaps.max()),
            "within_1pct": float(np.mean(gaps <= 0.01))}  # fmt: skip


def quality(gas: dict[str, ModuleType], cases: int, seeds: int) -> list[dict]:
    rows = []
    for n in (5, 8, 16):
        rng = np.random.default_rng(200 + n)
        costs: dict[str, list[float]] = {name: [] for name in gas}
        best = []
        for i in range(cases):
            problem = _problem(random_request(n, rng, i))
            known = []
            for name, ga in gas.items():
                runs = [float(ga.evolve(problem, ga.GAParams(), s).evaluation.cost[0])
                        for s in range(seeds)]  # fmt: skip
                long = ga.GAParams(**LONG_BUDGET)
                if hasattr(long, "patience_many"):  # as patient with any swarm
                    long = replace(long, patience_many=long.patience)
                known += [float(ga.evolve(problem, long, 100 + s).evaluation.cost[0])
                          for s in (0, 1)]  # fmt: skip
                costs[name] += runs
                known += runs
            best.append(min(known))
        for name in gas:
            rows.append({"drones": n, "ga": name, **_gap_stats(costs[name], best, seeds)})
    return rows


def latency(gas: dict[str, ModuleType], cases: int) -> list[dict]:
    rows = []
    for n in (3, 8, 16, 32):
        rng = np.random.default_rng(100 + n)
        wall: dict[str, list[float]] = {name: [] for name in gas}
        for i in range(cases):
            problem = _problem(random_request(n, rng, i))
            names = list(gas) if i % 2 == 0 else list(gas)[::-1]
            for name in names:
                t0 = time.perf_counter()
                gas[name].evolve(problem, gas[name].GAParams(), i)
                wall[name].append(1000.0 * (time.perf_counter() - t0))
        row: dict = {"drones": n}
        for name, ms in wall.items():
            row[f"{name}_p50_ms"] = float(np.percentile(ms, 50))
            row[f"{name}_p99_ms"] = float(np.percentile(ms, 99))
        rows.append(row)
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("rev", help="the earlier commit (a git revision)")
    parser.add_argument("--cases", type=int, default=10)
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--json", type=Path, default=ROOT / "runs" / "bench_ga_against.json")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        gas = {args.rev: load_ga(args.rev, Path(tmp)), "this": this_ga}
        report = {"rev": args.rev, "quality": quality(gas, args.cases, args.seeds)}
        print(f"gap to the best known plan ({args.cases} encounters x {args.seeds} seeds)")
        print(f"{'drones':>6} {'ga':>10} {'mean gap':>9} {'worst gap':>10} {'within 1 %':>11}")
        for r in report["quality"]:
            print(f"{r['drones']:>6} {r['ga']:>10} {100 * r['mean_gap']:>8.2f}% "
                  f"{100 * r['worst_gap']:>9.1f}% {100 * r['within_1pct']:>10.0f}%")  # fmt: skip
        report["latency"] = latency(gas, 2 * args.cases)
    print(f"\nevolve wall time, {2 * args.cases} encounters, side by side")
    print(f"{'drones':>6} {args.rev + ' p50/p99 ms':>22} {'this p50/p99 ms':>18} {'p50 ratio':>10}")
    for r in report["latency"]:
        old = f"{r[args.rev + '_p50_ms']:.1f} / {r[args.rev + '_p99_ms']:.1f}"
        new = f"{r['this_p50_ms']:.1f} / {r['this_p99_ms']:.1f}"
        ratio = r["this_p50_ms"] / r[args.rev + "_p50_ms"]
        print(f"{r['drones']:>6} {old:>22} {new:>18} {ratio:>10.2f}")
    write_report(args.json, report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
