"""brake, the simplest baseline: the formation keeps its slots and makes no plans; while a
threat is raised the reference stands still, so the whole formation stops where it is and
waits for the obstacle to go by, then flies on. The safety filter keeps every vehicle clear
of an obstacle that comes at it anyway."""

from __future__ import annotations

from dataclasses import dataclass

from flightsw.core.methods.base import FormationMethod, ReferenceChoice, Tick
from flightsw.core.phase import Phase


@dataclass(frozen=True)
class Brake(FormationMethod):
    name = "brake"
    makes_plans = False

    def reference(self, tick: Tick, slot: int, lag_s: float) -> ReferenceChoice:
        last_t = tick.state.last_t_s
        threatened = tick.threat is not None and tick.threat.raised
        if tick.go_time_s is None or last_t is None or tick.phase is Phase.FORM_UP:
            return ReferenceChoice(lag_s)
        if threatened:
            return ReferenceChoice(lag_s + (tick.t_s - last_t), stopped=True)
        return ReferenceChoice(lag_s)
