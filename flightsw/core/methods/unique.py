"""unique, the dedicated-leader baseline: vehicle 1 leads throughout, the followers keep
their slots relative to its actual position, and its route clock waits for it after an
avoidance."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from flightsw.core.messages import StateMsg
from flightsw.core.methods.base import FormationMethod, ReferenceChoice, Tick
from flightsw.core.phase import Phase
from flightsw.core.threat import assess
from flightsw.core.tracking import Track
from flightsw.core.unique import LEADER_ID, leader_lag_s, off_slot_line_m

if TYPE_CHECKING:
    from flightsw.core.agent import AgentState


@dataclass(frozen=True)
class Unique(FormationMethod):
    name = "unique"

    def follows_leader(self, state: AgentState, phase: Phase, live: Mapping[int, StateMsg]) -> bool:
        """A follower, its leader heard, after departure."""
        return state.vehicle_id != LEADER_ID and phase is not Phase.FORM_UP and LEADER_ID in live

    def reference(self, tick: Tick, slot: int, lag_s: float) -> ReferenceChoice:
        state = tick.state
        if state.vehicle_id != LEADER_ID or tick.go_time_s is None:
            return ReferenceChoice(lag_s)
        waits = leader_waits(
            state, tick.phase, tick.own_ne, tick.reference_ne, tick.sighted, tick.t_s
        )
        lag_s = leader_lag(state, tick.phase, lag_s, tick.own_ne, tick.go_time_s, tick.t_s, waits)
        return ReferenceChoice(lag_s, stopped=waits)

    def plan_reference(
        self, reference_ne: np.ndarray, reference_vel_ne: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """The reference follows the leader or waits for it: the grid goes where it is."""
        return reference_ne, reference_vel_ne


def leader_waits(
    state: AgentState,
    phase: Phase,
    own_ne: tuple[float, ...],
    reference_ne: np.ndarray,
    confirmed: list[Track],
    t: float,
) -> bool:
    """Does the unique baseline's leader wait for itself: after a plan, while it is off its
    slot's line, its route clock stands still (:func:`flightsw.core.unique.leader_lag_s`)
    and the swarm with it, unless a tracked obstacle would reach the formation standing
    at ``reference_ne`` (an obstacle that follows the swarm): then the clock runs on."""
    mission = state.mission
    if phase is not Phase.REFORM:
        return False
    off_line = off_slot_line_m(mission.route, np.asarray(own_ne), mission.slot_offsets_ne_m[0])
    if off_line <= mission.reform.done_slot_error_m:
        return False
    offsets = mission.slot_offsets_ne_m[: mission.size]
    return not any(
        assess(
            track,
            t_s=t,
            reference_ne_m=reference_ne,
            planned_vel_ne_m_s=np.zeros(2),
            slot_offsets_ne_m=offsets,
            min_separation_m=mission.min_separation_m,
            tracker=mission.tracker,
            params=mission.threat,
        ).raised
        for track in confirmed
    )


def leader_lag(
    state: AgentState,
    phase: Phase,
    lag_s: float,
    own_ne: tuple[float, ...],
    go_time: float,
    t: float,
    waits: bool,
) -> float:
    """The dedicated leader's route-clock lag after this tick (unique baseline); ``waits``:
    :func:`leader_waits`."""
    mission = state.mission
    if phase is Phase.FORM_UP or state.last_t_s is None:
        return lag_s
    return leader_lag_s(
        lag_s=lag_s,
        dt_s=t - state.last_t_s,
        t_s=t,
        go_time_s=go_time,
        route=mission.route,
        apex_forward_m=float(mission.slots_fr_m[0][0]),
        leader_ne_m=np.asarray(own_ne),
        avoiding=phase is Phase.AVOID,
        displaced=waits,
    )
