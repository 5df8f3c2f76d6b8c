"""Fast-simulator flights shared by the scenario tests: each distinct scenario is flown once
per test run. The fast simulator is deterministic for a scenario (``test_formation_flight``
checks it by flying one twice), so a test that needs a flight another test already made gets
that result; the paper flights are each wanted by several tests. A test that patches the
simulator or the planner flies with ``run_fast`` itself."""

from __future__ import annotations

import msgspec

from flightsw.core.config import Scenario
from sitl.fastsim import run_fast
from sitl.result import SimResult

_FLOWN: dict[bytes, SimResult] = {}


def fly(scenario: Scenario) -> SimResult:
    """``run_fast(scenario)``, flown at most once per distinct scenario."""
    key = msgspec.json.encode(scenario)
    if key not in _FLOWN:
        _FLOWN[key] = run_fast(scenario)
    return _FLOWN[key]
