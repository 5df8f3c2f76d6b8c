"""The phase transitions, case by case."""

from __future__ import annotations

import pytest

from flightsw.core.phase import Phase, PhaseInputs, next_phase

F, C, A, R, X = Phase.FORM_UP, Phase.CRUISE, Phase.AVOID, Phase.REFORM, Phase.ARRIVED


def inputs(phase, go=None, t=10.0, ready=False, plan=False, reformed=False, in_slot=False,
           done=False) -> PhaseInputs:  # fmt: skip
    return PhaseInputs(
        phase=phase, go_time_s=go, t_s=t, everyone_ready=ready, go_delay_s=1.0,
        flying_plan=plan, reformed=reformed, in_goal_slot=in_slot, route_done=lambda _go: done,
    )  # fmt: skip


CASES = [
    # (case, inputs, expected phase, expected departure)
    ("forming up, not everyone ready", inputs(F), F, None),
    ("everyone ready: departure set a delay ahead", inputs(F, ready=True), F, 11.0),
    ("departure reached: cruise", inputs(F, go=10.0), C, 10.0),
    ("departure not yet reached", inputs(F, go=10.5), F, 10.5),
    ("ready again after departure was set: kept", inputs(F, go=10.5, ready=True), F, 10.5),
    ("cruising, a plan flown: avoid", inputs(C, go=0.0, plan=True), A, 0.0),
    ("departing straight into a plan", inputs(F, go=10.0, plan=True), A, 10.0),
    ("avoiding, the plan over: reform", inputs(A, go=0.0), R, 0.0),
    ("avoiding, still flying the plan", inputs(A, go=0.0, plan=True, reformed=True), A, 0.0),
    ("reforming, a new plan: avoid again", inputs(R, go=0.0, plan=True), A, 0.0),
    ("reforming, not back yet", inputs(R, go=0.0, in_slot=True, done=True), R, 0.0),
    ("reformed: cruise", inputs(R, go=0.0, reformed=True), C, 0.0),
    ("cruising in the goal slot, route done: arrived", inputs(C, go=0.0, in_slot=True, done=True),
     X, 0.0),
    ("route done but off the goal slot", inputs(C, go=0.0, done=True), C, 0.0),
    ("in the goal slot, route not done", inputs(C, go=0.0, in_slot=True), C, 0.0),
    ("arrived stays arrived", inputs(X, go=0.0, plan=True), X, 0.0),
]  # fmt: skip


@pytest.mark.parametrize(("case", "given", "phase", "go"), CASES, ids=[c[0] for c in CASES])
def test_next_phase(case, given, phase, go):
    assert next_phase(given) == (phase, go)


def test_the_route_is_asked_about_the_departure_just_set():
    asked = []
    i = PhaseInputs(
        phase=F, go_time_s=None, t_s=5.0, everyone_ready=True, go_delay_s=0.0, flying_plan=False,
        reformed=False, in_goal_slot=True, route_done=lambda go: asked.append(go) or False,
    )  # fmt: skip
    assert next_phase(i) == (C, 5.0) and asked == [5.0]
