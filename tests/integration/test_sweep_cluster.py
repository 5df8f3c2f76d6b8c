"""Sweeps on Dask distributed: flights as tasks on a local cluster of worker processes, the
same results as in one process, and a sweep killed mid-way that, started again, flies only
what it had not finished."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from flightsw.scenario_file import load_scenario
from tests.conftest import ROOT, SCENARIOS
from tools import sweep

pytestmark = pytest.mark.slow


def _short_flights(seeds: range) -> dict:
    base = load_scenario(SCENARIOS / "demo_v3.toml")
    return {f"demo_v3 seed={s}": base.with_method(seed=s) for s in seeds}


WALL_CLOCK = {"sim_wall_s", "realtime_factor", "plan_latency_max_ms"}
"""What a flight measures of the machine, not of the mission."""


def _flight(row: dict) -> dict:
    return {k: v for k, v in row.items() if k not in WALL_CLOCK}


def fly_on_worker(scenario) -> dict:
    """:func:`tools.sweep.fly`, and the Dask worker that flew it."""
    from distributed import get_worker

    return {**sweep.fly(scenario), "worker": get_worker().address}


def _store_keys(path) -> list[str]:
    return [json.loads(line)["key"] for line in path.read_text().splitlines() if line.strip()]


def test_a_local_cluster_flies_what_the_store_lacks_as_one_process_would(tmp_path):
    flights = _short_flights(range(1, 4))
    store = tmp_path / "flights.jsonl"
    first = {"demo_v3 seed=1": flights["demo_v3 seed=1"]}
    in_process = sweep.fly_keyed(first, workers=0, store=store)
    on_cluster = sweep.fly_keyed(flights, workers=2, store=store, function=fly_on_worker)
    assert on_cluster["demo_v3 seed=1"] == in_process["demo_v3 seed=1"]
    assert len(_store_keys(store)) == 3, "the stored flight is not flown again"
    flown = [on_cluster[f"demo_v3 seed={s}"] for s in (2, 3)]
    assert all(r["worker"].startswith("tcp://127.0.0.1:") for r in flown), "on a Dask worker"
    on_cluster = {k: {f: v for f, v in r.items() if f != "worker"} for k, r in on_cluster.items()}
    again = sweep.fly_keyed({"demo_v3 seed=2": flights["demo_v3 seed=2"]}, workers=0, store=None)
    assert _flight(again["demo_v3 seed=2"]) == _flight(on_cluster["demo_v3 seed=2"]), (
        "a worker flies as this process does"
    )
    assert {r["collisions"] for r in on_cluster.values()} == {0}


def test_a_killed_sweep_started_again_flies_only_what_it_had_not_finished(tmp_path):
    store, out = tmp_path / "flights.jsonl", tmp_path / "lc.json"
    command = [
        sys.executable, "-m", "tools.leader_changes", "--scenario",
        str(SCENARIOS / "demo_v3.toml"), "--seeds", "6", "--workers", "1",
        "--store", str(store), "--json", str(out),
    ]  # fmt: skip
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        command, cwd=ROOT, env=env, start_new_session=True,
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 120.0
        while time.monotonic() < deadline and proc.poll() is None:
            if store.exists() and len(_store_keys(store)) >= 2:
                break
            time.sleep(0.2)
        assert proc.poll() is None, "the sweep finished before it could be killed"
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the tool, its scheduler and its worker
        proc.wait(10)
    finished = len(_store_keys(store))
    assert 2 <= finished < 6
    rerun = subprocess.run(command, cwd=ROOT, env=env, capture_output=True, text=True,
                           timeout=300)  # fmt: skip
    assert rerun.returncode == 0, rerun.stderr[-2000:]
    assert f"{finished} of 6 flights already in" in rerun.stdout
    keys = _store_keys(store)
    assert len(keys) == len(set(keys)) == 6, "no flight flown twice"
    assert len(json.loads(out.read_text())["runs"]) == 6
