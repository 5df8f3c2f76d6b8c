"""What flying a sweep on Dask distributed costs: flights per minute with 1 and 2 local
workers, and the overhead per task against a plain process pool.

    python -m tools.bench_sweep [--flights 8] [--tasks 200] [--json FILE]

Flights: ``demo_v3`` with seeds 1..``--flights`` (about a minute of mission each), as Dask
tasks on a local cluster of 1 and of 2 worker processes (:func:`tools.sweep.dask_client`),
and on a ``ProcessPoolExecutor`` of 2 for comparison. Start-up (the workers started, what a
flight imports imported) is timed apart.
Overhead: ``--tasks`` tasks that do nothing, on 2 workers of each, wall time per task. All
measured side by side in one run; on a shared machine compare the ratios, not the times.
"""

from __future__ import annotations

import argparse
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

from flightsw.scenario_file import load_scenario
from tools.benchlib import ROOT, write_report
from tools.sweep import dask_client, fly


def nothing(x: int) -> int:
    return x


def warm() -> None:
    """Import what a flight needs (a pool's workers do it at their first task, here part of
    start-up on both runners)."""
    import tools.sweep  # noqa: F401


def on_cluster(workers: int, function, items: list) -> dict:
    t0 = time.perf_counter()
    with dask_client(workers) as client:
        client.wait_for_workers(workers)
        client.run(warm)
        t1 = time.perf_counter()
        from distributed import as_completed as finished

        futures = [client.submit(function, item, pure=False) for item in items]
        for future in finished(futures):
            future.result()
        t2 = time.perf_counter()
    return {"startup_s": t1 - t0, "wall_s": t2 - t1}


def on_pool(workers: int, function, items: list) -> dict:
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=workers) as pool:
        list(pool.map(nothing, range(workers)))  # the workers started
        t1 = time.perf_counter()
        for future in as_completed([pool.submit(function, item) for item in items]):
            future.result()
        t2 = time.perf_counter()
    return {"startup_s": t1 - t0, "wall_s": t2 - t1}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--flights", type=int, default=8)
    parser.add_argument("--tasks", type=int, default=200)
    parser.add_argument("--json", type=Path, default=ROOT / "runs" / "bench_sweep.json")
    args = parser.parse_args(argv)
    base = load_scenario(ROOT / "configs" / "scenarios" / "demo_v3.toml")
    flights = [base.with_method(seed=s) for s in range(1, args.flights + 1)]

    rows = []
    for label, runner, workers in (
        ("Dask, 1 worker", on_cluster, 1),
        ("Dask, 2 workers", on_cluster, 2),
        ("process pool, 2", on_pool, 2),
    ):
        f = runner(workers, fly, flights)
        o = runner(workers, nothing, list(range(args.tasks))) if workers == 2 else None
        rows.append({
            "runner": label, "workers": workers, "startup_s": f["startup_s"],
            "flights": args.flights, "flights_wall_s": f["wall_s"],
            "flights_per_min": 60.0 * args.flights / f["wall_s"],
            "overhead_per_task_ms": None if o is None else 1000.0 * o["wall_s"] / args.tasks,
        })  # fmt: skip

    head = f"{'runner':<16} {'start-up s':>10} {'flights/min':>11} {'overhead/task ms':>16}"
    print(head)
    print("-" * len(head))
    for r in rows:
        overhead = "—" if r["overhead_per_task_ms"] is None else f"{r['overhead_per_task_ms']:.2f}"
        print(f"{r['runner']:<16} {r['startup_s']:>10.2f} {r['flights_per_min']:>11.1f} "
              f"{overhead:>16}")  # fmt: skip
    one, two = rows[0]["flights_per_min"], rows[1]["flights_per_min"]
    print(f"\n{args.flights} demo_v3 flights; 2 workers / 1 worker: {two / one:.2f}x; Dask / "
          f"process pool at 2 workers: {two / rows[2]['flights_per_min']:.2f}x; overhead: "
          f"{args.tasks} empty tasks")  # fmt: skip
    write_report(args.json, {"rows": rows})
    return 0


if __name__ == "__main__":
    sys.exit(main())
