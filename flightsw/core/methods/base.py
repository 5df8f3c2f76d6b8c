"""What a formation method decides, and when the step asks it.

``step`` (:mod:`flightsw.core.agent`) does what every method shares: perception, the phase,
the plans the swarm agrees on, the safety filter. At four points it asks the method:

1. :meth:`FormationMethod.follows_leader`: does this vehicle take its slot relative to a
   leader's actual position instead of the route's reference?
2. :meth:`FormationMethod.assign`: which slot it holds now (and the registration behind it).
3. :meth:`FormationMethod.reference`: how much route time the reference has given up, whether
   it is giving up ground now, and whether it stands still.
4. :meth:`FormationMethod.steer`: the last say over the setpoint before the safety filter.

and reads :attr:`FormationMethod.makes_plans` (does a threat ask the avoidance planner for a
plan) and :meth:`FormationMethod.plan_reference` (where the plan's grid is laid).
:class:`FormationMethod`'s own answers are those of a method that keeps the slots of the
start and the route's clock; a method subclasses it and overrides what it changes.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING

import msgspec
import numpy as np

from flightsw.core.messages import PlanMsg, StateMsg
from flightsw.core.phase import Phase
from flightsw.core.reform import Registration
from flightsw.core.threat import Threat
from flightsw.core.tracking import Track

if TYPE_CHECKING:
    from flightsw.core.agent import AgentState


class Tick(msgspec.Struct, frozen=True):
    """One vehicle's view at one step, as far as a method needs it (a struct: one is made
    every step)."""

    state: AgentState
    """The state before this step (its phase, slot and lag are the previous tick's)."""
    phase: Phase
    """The phase after this step's transition."""
    t_s: float
    go_time_s: float | None
    live: Mapping[int, StateMsg]
    """The peers heard within the timeout."""
    own_ne: tuple[float, ...]
    own_vel: tuple[float, ...]
    reference_ne: np.ndarray
    """The reference before the method's :meth:`FormationMethod.reference` (north-east)."""
    flown: PlanMsg | None
    """The plan flown this tick (None: none)."""
    adopted: PlanMsg | None
    """The plan the swarm last agreed on, flown or not."""
    sighted: list[Track]
    """Confirmed tracks seen recently (predicted to ``t_s``)."""
    confirmed: list[Track]
    threat: Threat | None


class ReferenceChoice(msgspec.Struct, frozen=True):
    lag_s: float
    """Route time the reference has given up so far."""
    giving_way: bool = False
    """The reference is giving up ground now (the re-formation flies lanes back gently)."""
    stopped: bool = False
    """The reference stands still this tick (its velocity feed-forward is zero)."""


class FormationMethod:
    """A formation method. As given here: every vehicle keeps the slot it started in, the
    reference keeps the route's clock, and a threat asks for a plan."""

    name = "fixed slots"

    makes_plans = True

    def follows_leader(self, state: AgentState, phase: Phase, live: Mapping[int, StateMsg]) -> bool:
        return False

    def assign(self, tick: Tick) -> tuple[int, Registration | None]:
        return tick.state.slot, tick.state.registration

    def reference(self, tick: Tick, slot: int, lag_s: float) -> ReferenceChoice:
        return ReferenceChoice(lag_s)

    def plan_reference(
        self, reference_ne: np.ndarray, reference_vel_ne: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """Where the planner lays its grid when not on the route's clock (None: it is)."""
        return None

    def steer(
        self, tick: Tick, target_ne: np.ndarray, target_vel_ne: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        return target_ne, target_vel_ne
