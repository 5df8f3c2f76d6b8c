"""cpsr, the paper's method: slots re-assigned by point set registration along the plan,
so that whoever reaches the apex first leads (the dynamic leader), and a reference that gives
up what ground the swarm cannot make up."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from flightsw.core.membership import slots_without_lost
from flightsw.core.messages import PlanMsg, StateMsg, state_ne_at
from flightsw.core.methods.base import FormationMethod, ReferenceChoice, Tick
from flightsw.core.phase import Phase
from flightsw.core.planner import recoverable_m
from flightsw.core.reform import Registration, advance, start_registration
from flightsw.core.unique import route_time_at_s

if TYPE_CHECKING:
    from flightsw.core.agent import AgentState


@dataclass(frozen=True)
class Cpsr(FormationMethod):
    name = "cpsr"

    def assign(self, tick: Tick) -> tuple[int, Registration | None]:
        state, phase, go_time = tick.state, tick.phase, tick.go_time_s
        slot, registration = state.slot, state.registration
        if go_time is None:
            return slot, registration
        if Phase.AVOID in (phase, state.phase):
            registration = register(
                state, tick.flown or tick.adopted, registration, tick.live,
                go_time + state.lag_s, tick.t_s,
            )  # fmt: skip
            own = registration.slot_of(state.vehicle_id) if registration is not None else None
            return (own if own is not None else slot), registration
        if phase in (Phase.CRUISE, Phase.REFORM):
            slot = slot_without_lost(state, slot, tick.live, tick.t_s)
        return slot, registration

    def reference(self, tick: Tick, slot: int, lag_s: float) -> ReferenceChoice:
        state, live = tick.state, tick.live
        reforming = tick.phase is Phase.REFORM or (
            tick.phase is Phase.CRUISE and any(m.phase == Phase.REFORM.value for m in live.values())
        )
        if tick.go_time_s is None or state.last_t_s is None or not reforming:
            return ReferenceChoice(lag_s)
        lag_s, giving_way = reference_gives_way(
            state, lag_s, tick.own_ne, live, slot, tick.go_time_s, tick.t_s
        )
        return ReferenceChoice(lag_s, giving_way=giving_way)


def register(
    state: AgentState,
    plan: PlanMsg | None,
    registration: Registration | None,
    live: Mapping[int, StateMsg],
    go_time: float,
    t: float,
) -> Registration | None:
    """Registration along the adopted plan, up to ``t`` (see :mod:`flightsw.core.reform`);
    ``go_time``: the departure plus the route time the reference has given up.

    A new plan starts from the slots held when it was adopted: those of the previous
    registration if it had the same vehicles, else the slots the vehicles broadcast (an
    unknown one is -1, which makes the held assignment invalid and replaced at once)."""
    mission = state.mission
    if plan is None or state.vehicle_id not in plan.vehicle_ids or t < plan.t0_s:
        return registration
    if registration is None or (registration.epoch, registration.proposer_id) != (
        plan.epoch,
        plan.proposer_id,
    ):
        if registration is not None and registration.vehicle_ids == tuple(plan.vehicle_ids):
            held = registration.held.slot_of_drone.tolist()
        else:
            held = [
                state.slot if vid == state.vehicle_id else live[vid].slot if vid in live else -1
                for vid in plan.vehicle_ids
            ]
        registration = start_registration(plan, held)
    if registration.final:
        return registration
    return advance(
        registration,
        plan,
        t_s=t,
        go_time_s=go_time,
        route=mission.route,
        slots_fr_m=mission.slots_fr_m,
        heading_rad=mission.heading_rad,
        lam=mission.lambda_,
        params=mission.reform,
        max_speed_m_s=mission.max_speed_m_s,
    )


LOSS_SETTLE_S = 1.0
"""A peer silent for between ``peer_timeout_s`` and this much longer is lost, but whether
others go with it is not settled yet: peers cut off together time out a state period or so
apart, and filling the formation in between moved a vehicle into the slot of one still
flying (a 2 | 1 partition on the full stack)."""


def slot_without_lost(
    state: AgentState, slot: int, live: Mapping[int, StateMsg], t_s: float
) -> int:
    """After a vehicle is lost, the live ones fill the front slots, the apex first
    (:mod:`flightsw.core.membership`); nothing changes while the live vehicles already hold
    exactly those slots, so this settles after one exchange of states.

    Only a vehicle that still hears a majority of the swarm (itself included) moves: one
    that hears fewer may be the one cut off, by a partition of the bus rather than by the
    others' loss, and the others fly on in their slots on the same reference. Taking the
    apex then flew it into the vehicle that held it (a 2 | 1 partition on the full stack,
    ``flightsw sim --partition``). It moves once every loss has settled
    (:data:`LOSS_SETTLE_S`)."""
    held = {state.vehicle_id: slot, **{vid: m.slot for vid, m in live.items()}}
    if sorted(held.values()) == list(range(len(held))):
        return slot
    if 2 * len(held) <= state.mission.size:
        return slot
    timeout_s = state.mission.peer_timeout_s
    if any(timeout_s < t_s - m.t_s <= timeout_s + LOSS_SETTLE_S for m in state.peers.values()):
        return slot
    return slots_without_lost(held, state.mission.slots_fr_m)[state.vehicle_id]


def reference_gives_way(
    state: AgentState,
    lag_s: float,
    own_ne: tuple[float, ...],
    live: Mapping[int, StateMsg],
    slot: int,
    go_time: float,
    t: float,
) -> tuple[float, bool]:
    """The reference's route-clock lag after this tick (cpsr, while the swarm re-forms), and
    whether the reference is giving up ground (or within a metre of it).

    The reference (the desired centroid) goes no further along the route than the rearmost
    vehicle's slot allows: the position each vehicle implies for it (its distance along the
    route less its slot's forward offset), the least of them, plus the ground that vehicle
    can still make up before the goal at its spare speed (:func:`recoverable_m`). Ground it
    cannot make up delays the mission anyway; given up, the formation is restored at once
    instead of at the goal. With the vehicles cruising at their top speed none can be made
    up; with a margin of 2 the cap binds only for a vehicle far behind near the goal. The
    clock never runs backward nor faster than time, and each vehicle computes it from the
    same states (its peers' predicted to now), so they agree to the states' age."""
    mission = state.mission
    route = mission.route
    u = route.direction_ne
    start = np.asarray(route.start_ne_m, dtype=float)
    forward = mission.slots_fr_m[:, 0]
    implied = float((np.asarray(own_ne[:2]) - start) @ u) - float(forward[slot])
    for m in live.values():
        if not 0 <= m.slot < len(forward):
            continue
        ne = np.array(state_ne_at(m, t))
        implied = min(implied, float((ne - start) @ u) - float(forward[m.slot]))
    tau_now = t - go_time - lag_s
    along_now, _ = route.distance_m(tau_now)
    allowance = recoverable_m(
        mission.max_speed_m_s, route.cruise_speed_m_s, route.length_m - along_now
    )
    cap = implied + allowance
    if along_now <= cap:
        return lag_s, along_now > cap - 1.0
    tau_before = (state.last_t_s if state.last_t_s is not None else t) - go_time - lag_s
    tau = max(tau_before, route_time_at_s(route, cap))
    return t - go_time - min(tau, tau_now), True
