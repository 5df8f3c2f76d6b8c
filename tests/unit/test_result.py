"""A saved result reads back as it was written: the metrics typed, the series exact."""

from __future__ import annotations

import json
import math
from dataclasses import asdict

import numpy as np
import pytest

from sitl.fastsim import run_fast
from sitl.result import SimMetrics, SimResult
from tests.unit.test_flightlog import demo_scenario


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    result = run_fast(demo_scenario(25.0))
    out = result.save(tmp_path_factory.mktemp("run"))
    return result, out


def test_load_reads_back_what_save_wrote(saved):
    result, out = saved
    loaded = SimResult.load(out)
    assert loaded.metrics.to_json_dict() == result.metrics.to_json_dict()
    assert loaded.metrics.min_separation_required_m == 2.0
    assert all(isinstance(e.seen_by, list) for e in loaded.metrics.obstacle_events)
    for name, want in asdict(result.series).items():
        np.testing.assert_array_equal(getattr(loaded.series, name), want, err_msg=name)


def test_unknown_keys_are_ignored_and_a_null_number_reads_as_nan(saved):
    """The full stack adds the agents' figures to the world's result.json; a non-finite
    number is written as null."""
    _, out = saved
    raw = json.loads((out / "result.json").read_text())
    raw |= {"agent_loop_p99_ms": 12.5, "realtime_factor": None, "energy_j": [None, 1.0, 2.0]}
    metrics = SimMetrics.from_json_dict(raw)
    assert math.isnan(metrics.realtime_factor)
    assert math.isnan(metrics.energy_j[0]) and metrics.energy_j[1:] == [1.0, 2.0]
    older = {k: v for k, v in raw.items() if k != "min_separation_required_m"}
    assert SimMetrics.from_json_dict(older).min_separation_required_m is None
