"""One plan for the whole swarm, with no single point of failure.

The lowest-id live vehicles (``PlannerParams.proposers`` of them, by default every one) are
the *proposers*: each that sees a raised threat and has no plan in force asks its planner
for one, for the next *epoch*, and broadcasts the result. The others are in reserve: one
that has needed a plan for ``reserve_wait_s`` without hearing a new proposal asks for one
itself, so a lost proposer (still counted live until its peer timeout) delays the plan by
that much at most.
Every vehicle adopts, among the proposals it holds, the highest epoch's best (lowest score,
then lowest proposer id): a deterministic rule, so vehicles holding the same proposals adopt
the same plan. Proposals start ``commit_delay_s`` after they are requested and are repeated
until then, so under message loss every vehicle still hears every proposal before anyone
acts on it; a better proposal that arrives after the adopted plan has started is not
switched to (the swarm would be torn between two plans mid-manoeuvre). If a proposer is
lost, the others' proposals remain, and a vehicle that made one always holds its own. A plan
that the live track shows to be unsafe (the obstacle turned or sped up) makes the vehicle
ask for the next epoch.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import msgspec
from msgspec.structs import replace

from flightsw.core.messages import PlanMsg
from flightsw.core.planner import plan_end_s, plan_rank

REQUEST_TIMEOUT_S = 3.0
"""A request whose plan has not come back by then may be made again."""


class PlanningState(msgspec.Struct, frozen=True):
    adopted: PlanMsg | None = None
    candidates: Mapping[tuple[int, int], PlanMsg] = msgspec.field(default_factory=dict)
    """Proposals held, by (epoch, proposer id); only the newest epochs are kept."""
    requested_epoch: int | None = None
    requested_at_s: float = -1e9
    last_broadcast_s: float = -1e9
    relayed: tuple[int, int] | None = None
    """(epoch, proposer) of the last plan of another vehicle we passed on."""
    need_since: tuple[float, int] | None = None
    """When this vehicle began to need a plan that no proposal has answered, and the
    newest epoch it held then (a reserve's clock; reset by a newer proposal)."""
    superseded: PlanMsg | None = None
    """The plan that was being flown when ``adopted`` replaced it before its start: it is
    flown on until then (dropping to the formation slot for the commit delay would steer
    straight at the obstacle the plans go around)."""

    @property
    def latest_epoch(self) -> int:
        epochs = [e for e, _ in self.candidates]
        if self.adopted is not None:
            epochs.append(self.adopted.epoch)
        return max(epochs, default=0)

    def in_force(self, t_s: float) -> bool:
        """An adopted plan not yet finished (it may not have started)."""
        return self.adopted is not None and t_s < plan_end_s(self.adopted)

    def flown(self, t_s: float) -> PlanMsg | None:
        """The plan being flown at ``t_s``: the adopted one once started, until then the
        one it superseded, while that is in force."""
        plan = self.adopted
        if plan is not None and t_s >= plan.t0_s:
            return plan if t_s < plan_end_s(plan) else None
        old = self.superseded
        if old is not None and old.t0_s <= t_s < plan_end_s(old):
            return old
        return None

    def executing(self, t_s: float) -> bool:
        return self.flown(t_s) is not None


def absorb(state: PlanningState, plans: Iterable[PlanMsg]) -> PlanningState:
    """Hold new proposals (own or received); forget those of superseded epochs."""
    plans = list(plans)
    if not plans:
        return state
    candidates = dict(state.candidates)
    for plan in plans:
        candidates[(plan.epoch, plan.proposer_id)] = plan
    newest = max(e for e, _ in candidates)
    candidates = {k: p for k, p in candidates.items() if k[0] >= newest - 1}
    return replace(state, candidates=candidates)


def choose(state: PlanningState, t_s: float) -> PlanningState:
    """Adopt the best proposal held, unless the adopted plan has started and is as new."""
    if not state.candidates:
        return state
    best = min(state.candidates.values(), key=plan_rank)
    current = state.adopted
    if current is not None:
        if plan_rank(best) >= plan_rank(current):
            return state
        if best.epoch == current.epoch and t_s >= current.t0_s:
            return state
    flying = state.flown(t_s)
    return replace(state, adopted=best, superseded=flying if t_s < best.t0_s else None)


def proposes(own_id: int, live_ids: Iterable[int], proposers: int | None) -> bool:
    """Is this vehicle among the ``proposers`` lowest ids of itself and its live peers
    (``None``: every vehicle proposes)?"""
    if proposers is None:
        return True
    lower = sum(1 for i in live_ids if i < own_id)
    return lower < proposers


def noted_need(state: PlanningState, needs_plan: bool, t_s: float) -> PlanningState:
    """Keep the reserve's clock: started when a need for a plan begins, restarted when a
    newer epoch is heard while it lasts, cleared when it ends."""
    if not needs_plan:
        return state if state.need_since is None else replace(state, need_since=None)
    if state.need_since is not None and state.need_since[1] == state.latest_epoch:
        return state
    return replace(state, need_since=(t_s, state.latest_epoch))


def reserve_due(state: PlanningState, t_s: float, wait_s: float) -> bool:
    """Has the need for a plan gone unanswered for ``wait_s``?"""
    return state.need_since is not None and t_s - state.need_since[0] >= wait_s - 1e-9


def may_request(state: PlanningState, t_s: float) -> bool:
    """No request of ours is still waiting: none made, or a proposal of its epoch is held
    (ours or a peer's), or it timed out."""
    if state.requested_epoch is None:
        return True
    answered = state.latest_epoch >= state.requested_epoch
    return answered or t_s - state.requested_at_s > REQUEST_TIMEOUT_S


def requested(state: PlanningState, epoch: int, t_s: float) -> PlanningState:
    return replace(state, requested_epoch=epoch, requested_at_s=t_s)


def to_broadcast(state: PlanningState, t_s: float, every_s: float, own_id: int) -> PlanMsg | None:
    """What to send before the adopted plan starts: our own proposal, repeated every
    ``every_s``; another vehicle's plan, passed on once when we adopt it (so a vehicle that
    missed the proposer's copies still hears it, without every vehicle flooding the bus)."""
    plan = state.adopted
    if plan is None or t_s >= plan.t0_s:
        return None
    if plan.proposer_id == own_id:
        return plan if t_s - state.last_broadcast_s >= every_s else None
    if state.relayed == (plan.epoch, plan.proposer_id):
        return None
    return msgspec.structs.replace(plan, sender_id=own_id)


def broadcast(state: PlanningState, t_s: float, plan: PlanMsg, own_id: int) -> PlanningState:
    """Note that ``plan`` was sent."""
    if plan.proposer_id == own_id:
        return replace(state, last_broadcast_s=t_s)
    return replace(state, relayed=(plan.epoch, plan.proposer_id))
