"""An agent whose clock is off from its peers' by as much as the agent runtime lets it start
with (:data:`flightsw.wire.CLOCK_SKEW_MAX_S`) flies the same mission, decisions shifted in
time by no more than the skew (fast simulator, ``demo_v3`` with its obstacle)."""

import itertools

import numpy as np
import pytest

from flightsw.scenario_file import load_scenario
from flightsw.wire import CLOCK_SKEW_MAX_S
from sitl.fastsim import FastSimOptions, run_fast
from tests.conftest import SCENARIOS
from tests.scenario.flights import fly


def _phase_changes(phases: np.ndarray, t_s: np.ndarray) -> list[tuple[str, float]]:
    """(phase, time it began) for one vehicle's reported phases."""
    changes, k = [], 0
    for phase, run in itertools.groupby(phases):
        changes.append((str(phase), float(t_s[k])))
        k += len(list(run))
    return changes


@pytest.fixture(scope="module")
def unskewed():
    scenario = load_scenario(SCENARIOS / "demo_v3.toml")
    return scenario, fly(scenario)


@pytest.mark.parametrize("skew_s", [0.5, -0.5])
def test_a_skew_within_the_window_changes_no_decision_by_more_than_the_skew(unskewed, skew_s):
    assert abs(skew_s) <= CLOCK_SKEW_MAX_S
    scenario, base = unskewed
    skewed = run_fast(scenario, FastSimOptions(clock_skew_s=(2, skew_s)))
    m, b = skewed.metrics, base.metrics
    assert m.completed and m.collisions == 0
    assert m.min_separation_m >= scenario.swarm.min_separation_m
    assert abs(m.mission_time_s - b.mission_time_s) <= abs(skew_s) + 1e-6
    # The same leader throughout, and every vehicle through the same phases (cruise, avoid,
    # re-form, cruise), each change within the skew of when it came unskewed, and two ticks:
    # re-formation ends on a threshold of distances, which the skew moves by its size times
    # the speed, so that crossing may move by a tick more than the skew.
    n = min(len(m_t := skewed.series.t_s), len(base.series.t_s))
    assert (skewed.series.leader_id[:n] == base.series.leader_id[:n]).all()
    tick_s = float(base.series.t_s[1] - base.series.t_s[0])
    for i in range(scenario.swarm.size):
        got = _phase_changes(skewed.series.phase[:, i], m_t)
        want = _phase_changes(base.series.phase[:, i], base.series.t_s)
        assert [p for p, _ in got] == [p for p, _ in want]
        assert "avoid" in [p for p, _ in got]
        for (_, t_got), (_, t_want) in zip(got, want, strict=True):
            assert abs(t_got - t_want) <= abs(skew_s) + 2 * tick_s + 1e-6
