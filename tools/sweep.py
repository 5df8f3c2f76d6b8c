"""What the comparison tools share: flights keyed and stored as they finish, costs against
the no-obstacle flight, and spread over seeds.

A flight is one fast-simulator mission, named by a key that says what it is (case, margin,
conditions, seed) and stored under that key and a digest of its whole scenario, so that a
``--set`` or a changed scenario file flies again instead of reusing another grid's flight
(a change of the code is not seen: delete the store then). :func:`fly_keyed` submits the
flights a store does not hold yet as tasks to Dask distributed: a local cluster of
``--workers`` processes (one per core by default), or the cluster whose scheduler
``--scheduler tcp://HOST:8786`` names. It appends each result to the store (JSON lines) the
moment it finishes: an interrupted sweep started again flies only what is missing, and a
finished flight is never flown twice. ``--workers 0`` flies in this process, one at a time
(no cluster: for profiling and debugging). :func:`costs` sets a flight
beside its no-obstacle twin (the same swarm, margin, conditions and seed); :func:`spread`
sums a column up over seeds.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import logging
import math
import os
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import TYPE_CHECKING

import msgspec
import numpy as np
from rich.progress import MofNCompleteColumn, Progress

from flightsw.core.config import Scenario
from flightsw.errors import ConfigError
from flightsw.overrides import add_set_argument, apply_overrides
from flightsw.scenario_file import load_scenario
from sitl.encounters import EncounterFamily, draw_encounters, load_family
from sitl.fastsim import run_fast
from tools.benchlib import ROOT

if TYPE_CHECKING:
    from distributed import Client

DROPPED = ("plan_latency_ms", "obstacle_events", "energy_model")
"""Metrics a sweep does not keep per flight (long lists, constant text)."""


RUNS = ROOT / "runs"


def add_sweep_arguments(parser: argparse.ArgumentParser, name: str, png: bool = True) -> None:
    """The flags every sweep shares: ``--set`` for every flight, ``--workers``, and its
    outputs under ``runs/``: ``NAME.json``, ``NAME.png``, the store ``NAME.flights.jsonl``."""
    add_set_argument(parser, "change a scenario key in every flight; repeatable")
    add_cluster_arguments(parser)
    parser.add_argument("--json", type=Path, default=RUNS / f"{name}.json")
    if png:
        parser.add_argument("--png", type=Path, default=RUNS / f"{name}.png")
    parser.add_argument(
        "--store", type=Path, default=RUNS / f"{name}.flights.jsonl",
        help="flights done so far (JSON lines; delete it to fly everything again)",
    )  # fmt: skip


def add_cluster_arguments(parser: argparse.ArgumentParser) -> None:
    """Where the flights fly: ``--workers`` local processes, or ``--scheduler``'s cluster."""
    parser.add_argument(
        "--workers", type=int, default=os.cpu_count() or 1,
        help="local Dask worker processes, one flight each at a time (default: one per core; "
        "0: fly in this process, one at a time)",
    )  # fmt: skip
    parser.add_argument(
        "--scheduler", metavar="tcp://HOST:8786",
        help="fly on this running Dask cluster instead (its workers need this repository "
        "and its virtual environment, started from the repository's root)",
    )  # fmt: skip


def fly(scenario: Scenario) -> dict:
    """One mission in the fast simulator: its metrics, plus the planner's work and the
    vehicle that led at the end."""
    result = run_fast(scenario)
    m = result.metrics
    row = {k: v for k, v in m.to_json_dict().items() if k not in DROPPED}
    row["plans_made"] = len(m.plan_latency_ms)
    row["plan_latency_max_ms"] = max(m.plan_latency_ms, default=None)
    row["final_leader"] = int(result.series.leader_id[-1])
    return row


@contextmanager
def dask_client(workers: int, scheduler: str | None = None) -> Iterator[Client]:
    """A Dask distributed client: of the cluster at ``scheduler``, or of a local cluster of
    ``workers`` single-threaded processes on loopback (no dashboard), closed on exit."""
    from distributed import Client, LocalCluster

    if scheduler is not None:
        with Client(scheduler) as client:
            yield client
        return
    # The worker processes log as distributed's configuration says when they import it:
    # errors only, like this process (silence_logs).
    os.environ.setdefault("DASK_LOGGING__DISTRIBUTED", "error")
    with (
        LocalCluster(
            n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
            dashboard_address=None, silence_logs=logging.ERROR,
        ) as cluster,
        Client(cluster) as client,
    ):  # fmt: skip
        try:
            yield client
        finally:
            # The workers first: one still running when the scheduler closes logs an error
            # (its heartbeat fails) although nothing was lost.
            with suppress(Exception):
                client.retire_workers(close_workers=True)


def run_tasks(
    function: Callable[[Scenario], dict],
    tasks: dict[str, Scenario],
    workers: int,
    scheduler: str | None,
    done: Callable[[str, dict], None],
) -> None:
    """``function`` on every task's scenario, ``done(key, result)`` as each finishes (in
    the order they finish): in this process for ``workers`` 0 without a scheduler, else as
    Dask tasks."""
    if not tasks:
        return
    if workers <= 0 and scheduler is None:
        for key, scenario in tasks.items():
            done(key, function(scenario))
        return
    from distributed import as_completed

    with dask_client(workers, scheduler) as client:
        futures = {client.submit(function, s, pure=False): k for k, s in tasks.items()}
        for future in as_completed(futures):
            done(futures[future], future.result())


def scenario_digest(scenario: Scenario) -> str:
    """A short digest of everything in ``scenario``: the same flight, the same digest."""
    return hashlib.sha256(msgspec.json.encode(scenario)).hexdigest()[:16]


def store_key(key: str, scenario: Scenario) -> str:
    return f"{key}@{scenario_digest(scenario)}"


def load_store(path: Path | None) -> dict[str, dict]:
    """The flights a store holds, by stored key (:func:`store_key`). A torn last line (a
    killed sweep) is ignored."""
    if path is None or not path.exists():
        return {}
    done = {}
    for line in path.read_text().splitlines():
        try:
            item = json.loads(line)
        except ValueError:
            continue
        done[item["key"]] = item["metrics"]
    return done


def fly_keyed(
    flights: dict[str, Scenario],
    workers: int,
    store: Path | None,
    scheduler: str | None = None,
    function: Callable[[Scenario], dict] = fly,
) -> dict[str, dict]:
    """The rows ``function`` gives (by default :func:`fly`'s metrics) for every flight in
    ``flights`` (key -> scenario), flying only those the store lacks (:func:`run_tasks`) and
    appending each to it as it finishes, with a progress bar (time left)."""
    stored = load_store(store)
    keys = {k: store_key(k, s) for k, s in flights.items()}
    done = {k: stored[keys[k]] for k in flights if keys[k] in stored}
    todo = [k for k in flights if k not in done]
    if store is not None:
        store.parent.mkdir(parents=True, exist_ok=True)
    if len(todo) < len(flights):
        print(f"{len(flights) - len(todo)} of {len(flights)} flights already in {store}")
    columns = (*Progress.get_default_columns(), MofNCompleteColumn())
    with Progress(*columns, transient=False) as bar:
        task = bar.add_task("flights", total=len(todo))

        def keep(key: str, metrics: dict) -> None:
            done[key] = metrics
            if store is not None:
                with store.open("a") as f:
                    f.write(json.dumps({"key": keys[key], "metrics": metrics}) + "\n")
            bar.advance(task)

        run_tasks(function, {k: flights[k] for k in todo}, workers, scheduler, keep)
    return {k: done[k] for k in flights}


def costs(flown: dict, free: dict) -> dict:
    """The cost columns of ``flown`` against its no-obstacle twin ``free``."""
    t, t0 = flown["mission_time_s"], free["mission_time_s"]
    path = np.asarray(flown["path_length_m"], float)
    path0 = np.asarray(free["path_length_m"], float)
    energy, energy0 = sum(flown["energy_j"]), sum(free["energy_j"])
    extra = path - path0
    return {
        "ratio": None if t is None or t0 is None else t / t0,
        "time_lost_s": None if t is None or t0 is None else t - t0,
        "extra_path_m": float(extra.mean()),
        "extra_path_max_m": float(extra.max()),
        "extra_path_pct": float(100.0 * extra.sum() / path0.sum()),
        "peak_speed_m_s": flown["peak_speed_m_s"],
        "time_above_cruise_s": float(np.mean(flown["time_above_cruise_s"])),
        "energy_ratio": energy / energy0 if energy0 > 0 else None,
    }


COST_COLUMNS = (
    "time_lost_s", "extra_path_m", "extra_path_pct", "peak_speed_m_s", "time_above_cruise_s",
    "energy_ratio",
)  # fmt: skip
"""The columns :func:`costs` adds, summed up over seeds by :func:`cost_spreads`."""


def cost_spreads(runs: list[dict]) -> dict:
    """:func:`spread` of every cost column over ``runs`` (flights with :func:`costs` merged)."""
    return {name: spread(r[name] for r in runs) for name in COST_COLUMNS}


PAPER_SCENARIOS = {3: "paper_v3", 8: "paper_v8"}
"""The paper's scenarios, by swarm size."""


def family_file(text: str) -> EncounterFamily:
    """``--family FILE``: the family file read and checked (a mistake is the flag's error)."""
    try:
        return load_family(text)
    except ConfigError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_family_argument(parser: argparse.ArgumentParser, what: str) -> None:
    parser.add_argument(
        "--family", type=family_file, metavar="FILE",
        help=f"fly {what} over this encounter family's encounters (seed N: its encounter "
        "N - 1, a swarm of each --sizes) instead of the paper scenarios",
    )  # fmt: skip


def flown_cases(
    family: EncounterFamily | None,
    sizes: list[int],
    seeds: list[int],
    parser: argparse.ArgumentParser,
) -> Callable[[int, int], Scenario]:
    """(swarm size, seed) -> the scenario a case flies: the paper's (``paper_v3``,
    ``paper_v8``), or seed N's encounter of the family (its encounter N - 1, with that swarm
    size)."""
    if family is None:
        unknown = [n for n in sizes if n not in PAPER_SCENARIOS]
        if unknown:
            parser.error(f"--sizes: {unknown} has no paper scenario (3 or 8; any with --family)")
        bases = {n: load_scenario(ROOT / "configs" / "scenarios" / f"{PAPER_SCENARIOS[n]}.toml")
                 for n in sizes}  # fmt: skip
        return lambda n, seed: bases[n]
    drawn = {
        n: draw_encounters(msgspec.structs.replace(family, sizes=[n]), max(seeds)) for n in sizes
    }
    return lambda n, seed: drawn[n][seed - 1][0]


def at_margin(
    base: Scenario, margin: float, conditions: str, seed: int, extra: list[str]
) -> Scenario:
    """``base`` at a speed margin (``max_speed_m_s`` = margin × cruise), in a conditions
    preset, with a seed and further ``--set`` assignments."""
    speed = margin * base.swarm.cruise_speed_m_s
    return apply_overrides(
        base,
        [
            f"sim.conditions={conditions}",
            f"swarm.max_speed_m_s={speed!r}",
            f"method.seed={seed}",
            *extra,
        ],
    )


def _known(values: Iterable[float | None]) -> list[float]:
    return [float(v) for v in values if v is not None and math.isfinite(v)]


def spread(values: Iterable[float | None], worst: str = "max") -> dict:
    """Mean, p10, p90 and worst (``max`` or ``min``) of the known values, and how many."""
    v = _known(values)
    if not v:
        return {"n": 0, "mean": None, "p10": None, "p90": None, "worst": None}
    return {
        "n": len(v),
        "mean": float(np.mean(v)),
        "p10": float(np.percentile(v, 10)),
        "p90": float(np.percentile(v, 90)),
        "worst": max(v) if worst == "max" else min(v),
    }


def fmt(value: float | None, spec: str = ".3f") -> str:
    return "—" if value is None else format(value, spec)
