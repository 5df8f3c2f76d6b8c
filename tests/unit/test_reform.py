"""Registration along a plan (who takes which slot while avoiding) and the unique baseline."""

import itertools
import math

import numpy as np
import pytest

from flightsw.core.agent import Mission, Phase, StepInputs, VehicleState, initial_state, step
from flightsw.core.messages import PlanMsg, StateMsg
from flightsw.core.reform import ReformParams, advance, sample_times_s, start_registration
from flightsw.core.tshape import fr_to_ne
from flightsw.core.unique import follower_target, leader_lag_s, route_time_at_s
from flightsw.scenario_file import load_scenario
from tests.conftest import SCENARIOS


@pytest.fixture
def mission():
    return Mission.from_scenario(load_scenario(SCENARIOS / "paper_v3.toml"))


def paper_plan(mission, t0_s=20.0, steps=6, yield_leader=True):
    """A plan of the paper's §3 shape on the moving reference (departure at 0): UAV2 and
    UAV3 fly on in their slots; UAV1 swerves right and, if ``yield_leader``, slows down
    until it is behind UAV2's slot (else it stays abreast of its own slot)."""
    step_s = 2.0
    slots_fr = mission.slots_fr_m[:3]
    apex, right = slots_fr[0], slots_fr[1]
    rows = []
    for vid in (1, 2, 3):
        wps = []
        for j in range(steps + 1):
            ref, _ = mission.route.reference(t0_s + j * step_s)
            frac = min(1.0, j / 3.0)
            if vid == 1:
                # The fall-back shows only once UAV1 is clear to the side (5 m out).
                back = (apex[0] - right[0] + 2.0) * frac if yield_leader else 0.0
                fr = apex + np.array([-back, right[1] * frac + 5.0 * min(1.0, 2 * frac)])
            else:
                fr = slots_fr[vid - 1]
            ne = ref + fr_to_ne(fr, mission.heading_rad)
            wps.append((float(ne[0]), float(ne[1])))
        rows.append(tuple(wps))
    return PlanMsg(
        sender_id=1, proposer_id=1, epoch=1, score=0.0, t0_s=t0_s, step_s=step_s,
        vehicle_ids=(1, 2, 3), waypoints_ne_m=tuple(rows),
        obstacle_ne_m=(0.0, 0.0), obstacle_vel_ne_m_s=(0.0, 0.0), obstacle_radius_m=1.0,
    )  # fmt: skip


def register(mission, plan, ticks):
    reg = start_registration(plan, [0, 1, 2])
    history = []
    for t in ticks:
        reg = advance(
            reg,
            plan,
            t_s=t,
            go_time_s=0.0,
            route=mission.route,
            slots_fr_m=mission.slots_fr_m,
            heading_rad=mission.heading_rad,
            lam=mission.lambda_,
            params=mission.reform,
        )
        history.append(reg.held.slot_of_drone.tolist())
    return reg, history


def test_a_leader_left_behind_the_wing_hands_over_the_apex_once(mission):
    plan = paper_plan(mission)
    end = plan.t0_s + 6 * plan.step_s
    # Two vehicles ticking at different rates and phases reach the same assignment at the
    # same sample time: the samples come from the plan, not from the ticks.
    reg_a, hist_a = register(mission, plan, np.arange(plan.t0_s, end + 0.5, 0.05))
    reg_b, _ = register(mission, plan, np.arange(plan.t0_s + 0.013, end + 0.5, 0.1))
    assert reg_a.final and reg_b.final
    assert reg_a.held.slot_of_drone.tolist() == [1, 0, 2], "UAV2 leads, UAV1 takes its slot"
    assert reg_b.held.slot_of_drone.tolist() == [1, 0, 2]
    assert reg_a.changed_at_s == reg_b.changed_at_s
    assert plan.t0_s < reg_a.changed_at_s < end, "the change happens while avoiding"
    changes = sum(a != b for a, b in itertools.pairwise(hist_a))
    assert changes == 1, "no flapping"
    assert reg_a.e_tps == 0.0 and reg_a.temperature_m2 == 0.0  # λ = 0: a pure assignment


def test_a_leader_that_keeps_ahead_keeps_the_apex(mission):
    plan = paper_plan(mission, yield_leader=False)
    reg, _ = register(mission, plan, [plan.t0_s + 20.0])
    assert reg.final and reg.held.slot_of_drone.tolist() == [0, 1, 2]
    assert math.isnan(reg.changed_at_s)


def test_tps_registration_reports_bending_energy_and_temperature(mission):
    from dataclasses import replace

    tps = replace(mission, lambda_=0.5)
    plan = paper_plan(tps)
    reg, _ = register(tps, plan, [plan.t0_s + 20.0])
    assert reg.held.slot_of_drone.tolist() == [1, 0, 2]
    assert reg.temperature_m2 > 0.0
    # Three points are matched by an affine map exactly: no bending.
    assert reg.e_tps == pytest.approx(0.0, abs=1e-9)


def test_sample_times_end_on_the_highest_disturbance(mission):
    plan = paper_plan(mission)
    times = sample_times_s(plan, 0.25, 1e9)
    assert times[0] == plan.t0_s and times[-1] == plan.t0_s + 12.0
    assert np.allclose(np.diff(times), 0.25)
    assert sample_times_s(plan, 0.25, plan.t0_s - 1.0) == []


def test_reform_params_defaults_are_documented_thresholds():
    params = ReformParams()
    assert params.done_slot_error_m == 1.0 and params.done_d_rms_m == 1.0


# --- the unique baseline --------------------------------------------------------------------


def test_route_time_inverts_the_route_profile(mission):
    route = mission.route
    for tau in (0.3, 1.0, 5.0, 80.0, route.duration_s - 0.5):
        assert route_time_at_s(route, route.distance_m(tau)[0]) == pytest.approx(tau, abs=1e-6)
    assert route_time_at_s(route, -1.0) == 0.0
    assert route_time_at_s(route, 1e9) == route.duration_s


def test_the_leaders_route_clock_waits_abeam_of_it_while_it_is_displaced(mission):
    route, apex_f = mission.route, float(mission.slots_fr_m[0][0])
    on_route = route.reference(50.0)[0] + mission.slot_offsets_ne_m[0]
    args = dict(t_s=50.0, go_time_s=0.0, route=route, apex_forward_m=apex_f, leader_ne_m=on_route)
    assert leader_lag_s(lag_s=1.0, dt_s=0.05, **args, avoiding=False, displaced=False) == 1.0
    # The leader is 2 m (1 s) ahead of its clock: the clock comes up abeam of it ...
    assert leader_lag_s(
        lag_s=1.0, dt_s=0.05, **args, avoiding=False, displaced=True
    ) == pytest.approx(0.0, abs=1e-6)
    # ... and then stands still while the leader stays there (the swarm waits) ...
    later = args | {"t_s": 50.05}
    assert leader_lag_s(lag_s=0.0, dt_s=0.05, **later, avoiding=False, displaced=True) == (
        pytest.approx(0.05, abs=1e-6)
    )
    # ... nor does it go back when the leader drifts back.
    behind = on_route - 4.0 * route.direction_ne
    later_behind = later | {"leader_ne_m": behind}
    assert leader_lag_s(lag_s=0.0, dt_s=0.05, **later_behind, avoiding=False, displaced=True) == (
        pytest.approx(0.05, abs=1e-6)
    )
    # While avoiding, the clock does not run ahead of the leader's own progress: 4 m behind
    # its slot costs 2 s at 2 m/s.
    behind = on_route - 4.0 * route.direction_ne
    lag = leader_lag_s(
        lag_s=0.0,
        dt_s=0.05,
        t_s=50.0,
        go_time_s=0.0,
        route=route,
        apex_forward_m=apex_f,
        leader_ne_m=behind,
        avoiding=True,
        displaced=False,
    )
    assert lag == pytest.approx(2.0, abs=1e-6)


def test_follower_slot_is_relative_to_the_leaders_actual_position(mission):
    leader = StateMsg(
        sender_id=1, t_s=10.0, pos_ned_m=(3.0, 40.0, -10.0), vel_ned_m_s=(0.0, 1.0, 0.0),
        phase="reform", slot=0, ready=False,
    )  # fmt: skip
    offsets = mission.slot_offsets_ne_m
    pos, vel = follower_target(leader, 10.5, offsets[1], offsets[0])
    assert np.allclose(pos, np.array([3.0, 40.5]) + offsets[1] - offsets[0])
    assert np.allclose(vel, [0.0, 1.0])


def test_unique_follower_steps_to_its_slot_behind_the_displaced_leader():
    scenario = load_scenario(SCENARIOS / "paper_v3.toml").with_method("unique")
    mission = Mission.from_scenario(scenario)
    state = initial_state(mission, 2)
    leader_ne = mission.route.reference(20.0)[0] + np.array([-6.0, -3.0])  # off the route
    msgs = (
        StateMsg(sender_id=1, t_s=20.0, pos_ned_m=(*leader_ne, -10.0), vel_ned_m_s=(0.0,) * 3,
                 phase="reform", slot=0, ready=False, go_time_s=0.0),
        StateMsg(sender_id=3, t_s=20.0, pos_ned_m=(0.0, 0.0, -10.0), vel_ned_m_s=(0.0,) * 3,
                 phase="cruise", slot=2, ready=False, go_time_s=0.0),
    )  # fmt: skip
    own = VehicleState(np.array([0.0, 0.0, -10.0]), np.zeros(3))
    state, out = step(state, StepInputs(20.0, own, msgs))
    expected = leader_ne + mission.slot_offsets_ne_m[1] - mission.slot_offsets_ne_m[0]
    assert out.diagnostics.phase is Phase.CRUISE
    assert np.allclose(out.setpoint.pos_ned_m[:2], expected)
    assert out.diagnostics.leader_id == 1
