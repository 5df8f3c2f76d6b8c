"""The figures' numbers: pairwise distances, and a render of a short flown run."""

from __future__ import annotations

import numpy as np

from flightsw.scenario_file import load_scenario
from sitl.fastsim import run_fast
from sitl.figures import Run, find_runs, pairwise_distances_m, render_all
from tests.conftest import SCENARIOS


def test_pairwise_distances_by_hand():
    pos = np.array([[[0.0, 0.0], [3.0, 4.0], [0.0, 8.0]]])  # one tick, three drones
    d = pairwise_distances_m(pos)
    assert set(d) == {"D21", "D31", "D32"}
    assert d["D21"][0] == 5.0
    assert d["D31"][0] == 8.0
    assert np.isclose(d["D32"][0], np.hypot(3.0, 4.0))


def test_every_figure_is_written_for_two_methods(tmp_path):
    scenario = load_scenario(SCENARIOS / "demo_v3.toml").without_obstacles()
    for method in ("cpsr", "unique"):
        run_fast(scenario.with_method(method)).save(tmp_path / method)
    runs = find_runs([tmp_path])
    assert [r.metrics["method"] for r in runs] == ["cpsr", "unique"]
    assert isinstance(runs[0], Run)
    written = render_all(runs, tmp_path / "figures")
    names = {p.name for p in written}
    assert {"traces.png", "mission_time.png", "snapshots_cpsr_3.png", "distances_unique_3.png",
            "formation_cpsr_3.png"} <= names  # fmt: skip
    assert all(p.stat().st_size > 10_000 for p in written)
