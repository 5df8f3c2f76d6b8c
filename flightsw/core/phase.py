"""A vehicle's mission phase, and the one function that moves it on.

form_up → cruise (everyone in its slot and the departure time reached) → avoid (a plan is
being flown) → reform (the plan is over) → cruise (back in the slot, the formation whole) →
arrived (in the goal slot, the route's clock run out). Avoid and reform can repeat.
"""

from __future__ import annotations

from collections.abc import Callable
from enum import StrEnum

import msgspec


class Phase(StrEnum):
    FORM_UP = "form_up"
    CRUISE = "cruise"
    AVOID = "avoid"
    REFORM = "reform"
    ARRIVED = "arrived"


class PhaseInputs(msgspec.Struct, frozen=True):
    """What decides the next phase, as one vehicle sees it at time ``t_s`` (a struct: one
    is made every step)."""

    phase: Phase
    go_time_s: float | None
    """The departure time the swarm agreed on (None: not yet)."""
    t_s: float
    everyone_ready: bool
    """This vehicle and every peer are in their slots and nearly still, all peers heard."""
    go_delay_s: float
    """How far ahead the departure is set once everyone is ready."""
    flying_plan: bool
    """A plan is being flown this tick."""
    reformed: bool
    """Back within the re-formation thresholds (slot error, d_rms)."""
    in_goal_slot: bool
    """Within the arrival tolerance of the slot."""
    route_done: Callable[[float], bool]
    """Has the reference stopped at the goal, for a departure at the given time?"""


def next_phase(i: PhaseInputs) -> tuple[Phase, float | None]:
    """The phase after this tick, and the departure time (set here once everyone is ready)."""
    phase, go_time = i.phase, i.go_time_s
    if phase is Phase.FORM_UP:
        if go_time is None and i.everyone_ready:
            go_time = i.t_s + i.go_delay_s
        if go_time is not None and i.t_s >= go_time:
            phase = Phase.CRUISE
    if phase in (Phase.CRUISE, Phase.REFORM) and i.flying_plan:
        phase = Phase.AVOID
    elif phase is Phase.AVOID and not i.flying_plan:
        phase = Phase.REFORM
    elif phase is Phase.REFORM and i.reformed:
        phase = Phase.CRUISE
    elif phase is Phase.CRUISE and go_time is not None and i.in_goal_slot and i.route_done(go_time):
        phase = Phase.ARRIVED
    return phase, go_time
