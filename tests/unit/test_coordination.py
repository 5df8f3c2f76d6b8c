"""Plan agreement: the deterministic adoption rule."""

import msgspec

from flightsw.core.coordination import (
    PlanningState,
    absorb,
    choose,
    may_request,
    noted_need,
    proposes,
    requested,
    reserve_due,
)
from flightsw.core.messages import PlanMsg


def plan(epoch=1, score=10.0, proposer=1, t0=5.0, steps=1):
    lanes = tuple(tuple((float(k), e) for k in range(steps + 1)) for e in (0.0, 5.0))
    return PlanMsg(
        sender_id=proposer, proposer_id=proposer, epoch=epoch, score=score, t0_s=t0, step_s=1.0,
        vehicle_ids=(1, 2), waypoints_ne_m=lanes,
        obstacle_ne_m=(10.0, 0.0), obstacle_vel_ne_m_s=(0.0, 0.0), obstacle_radius_m=1.0,
    )  # fmt: skip


def adopt(plans, t=0.0, state=None):
    return choose(absorb(state or PlanningState(), plans), t)


def test_best_score_then_lowest_proposer():
    s = adopt([plan(score=12.0, proposer=1), plan(score=10.0, proposer=3)])
    assert s.adopted.proposer_id == 3
    s = adopt([plan(score=10.0, proposer=3), plan(score=10.0, proposer=2)])
    assert s.adopted.proposer_id == 2


def test_arrival_order_does_not_matter():
    a, b, c = plan(score=11.0, proposer=1), plan(score=9.0, proposer=2), plan(score=9.0, proposer=3)
    first = adopt([c]), adopt([a])
    assert adopt([a, b], state=first[0]).adopted == adopt([b, c], state=first[1]).adopted == b


def test_a_newer_epoch_wins_even_after_the_start():
    s = adopt([plan(epoch=1, score=1.0)], t=0.0)
    s = adopt([plan(epoch=2, score=50.0, proposer=2, t0=9.0)], t=6.0, state=s)
    assert s.adopted.epoch == 2


def test_no_switch_within_an_epoch_once_the_plan_has_started():
    s = adopt([plan(score=10.0, proposer=1, t0=5.0)], t=0.0)
    before = adopt([plan(score=5.0, proposer=2, t0=5.0)], t=4.9, state=s)
    after = adopt([plan(score=5.0, proposer=2, t0=5.0)], t=5.1, state=s)
    assert before.adopted.proposer_id == 2
    assert after.adopted.proposer_id == 1


def test_a_started_plan_is_flown_until_the_one_replacing_it_starts():
    first = plan(epoch=1, t0=5.0, steps=10)
    s = adopt([first], t=4.0)
    assert s.flown(4.0) is None and s.flown(6.0) == first
    second = plan(epoch=2, proposer=2, t0=7.0, steps=10)
    s = adopt([second], t=6.0, state=s)
    assert s.adopted == second
    assert s.flown(6.5) == first and s.executing(6.5)
    assert s.flown(7.0) == second
    # A plan replaced before it started is not flown.
    s = adopt([plan(epoch=3, proposer=1, t0=8.0, steps=10)], t=6.5, state=adopt([first], t=4.0))
    s = adopt([plan(epoch=4, proposer=2, t0=9.0, steps=10)], t=7.0, state=s)
    assert s.flown(7.5) == first, "the plan last flown is kept through two replacements"
    s = adopt([plan(epoch=2, t0=5.5)], t=5.2, state=adopt([plan(epoch=1, t0=6.0)], t=5.0))
    assert s.flown(5.3) is None


def test_relayed_copies_are_the_same_candidate():
    p = plan(proposer=2)
    relayed = msgspec.structs.replace(p, sender_id=3)
    s = absorb(PlanningState(), [p, relayed])
    assert len(s.candidates) == 1


def test_requests_wait_for_an_answer_or_time_out():
    s = requested(PlanningState(), 1, 10.0)
    assert not may_request(s, 11.0)
    assert may_request(absorb(s, [plan(epoch=1)]), 11.0)
    assert may_request(s, 14.0)


def test_the_lowest_live_ids_propose_and_every_vehicle_by_default():
    assert [v for v in range(1, 9) if proposes(v, set(range(1, 9)) - {v}, 3)] == [1, 2, 3]
    # Vehicle 2 silent: vehicle 4 moves up.
    assert [v for v in (1, 3, 4, 5) if proposes(v, {1, 3, 4, 5} - {v}, 3)] == [1, 3, 4]
    assert all(proposes(v, set(range(1, 9)) - {v}, None) for v in range(1, 9))


def test_a_reserve_plans_only_when_no_proposal_answers_the_need():
    s = noted_need(PlanningState(), True, 10.0)
    assert not reserve_due(s, 10.4, 0.5)
    s = noted_need(s, True, 10.4)  # the need goes on: the clock keeps its start
    assert reserve_due(s, 10.5, 0.5)
    # A proposal heard restarts the clock; the need ending clears it.
    heard = noted_need(absorb(s, [plan(epoch=1)]), True, 10.45)
    assert not reserve_due(heard, 10.9, 0.5) and reserve_due(heard, 10.95, 0.5)
    assert not reserve_due(noted_need(s, False, 10.5), 11.0, 0.5)
