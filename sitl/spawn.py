"""Where a scenario's vehicles start, shared by the fast simulator and the mock autopilot."""

from __future__ import annotations

import numpy as np

from flightsw.core.config import Scenario
from flightsw.core.formation import formation_slots_fr_m
from flightsw.core.tshape import spawn_positions_ne_m


def scenario_spawn_ne_m(scenario: Scenario, seed: int | None = None) -> np.ndarray:
    """Spawn points ``(n, 2)`` (north, east, swarm frame) of vehicle ids 1..n in order: the
    formation at the route's start with the scenario's seeded jitter."""
    swarm = scenario.swarm
    slots = formation_slots_fr_m(swarm)[: swarm.size]
    rng = np.random.default_rng([scenario.method.seed if seed is None else seed, 0x5EED])
    return spawn_positions_ne_m(
        slots,
        np.asarray(scenario.mission.start_ne_m),
        np.asarray(scenario.mission.goal_ne_m),
        scenario.sim.spawn_jitter_m,
        rng,
    )
