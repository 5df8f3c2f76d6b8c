"""The pure step function: form up, agree a departure, cruise, arrive."""

import dataclasses
import math

import msgspec
import numpy as np
import pytest

from flightsw.core.agent import (
    Mission,
    Phase,
    StepInputs,
    VehicleState,
    initial_state,
    step,
)
from flightsw.core.messages import StateMsg
from flightsw.scenario_file import load_scenario
from tests.conftest import SCENARIOS


@pytest.fixture
def mission():
    return Mission.from_scenario(load_scenario(SCENARIOS / "demo_v3.toml"))


def at_slot(mission, vid, t=0.0):
    ne = mission.tshape(mission.route.start_ne_m).slot_ne_m(vid - 1)
    return VehicleState(np.array([ne[0], ne[1], -mission.altitude_m]), np.zeros(3))


def peer_msg(mission, vid, t, ready=True, go_time=None):
    own = at_slot(mission, vid)
    return StateMsg(
        sender_id=vid, t_s=t, pos_ned_m=tuple(own.pos_ned_m), vel_ned_m_s=(0.0, 0.0, 0.0),
        phase="form_up", slot=vid - 1, ready=ready, go_time_s=go_time,
    )  # fmt: skip


def test_step_is_pure_and_deterministic(mission):
    state = initial_state(mission, 1)
    inputs = StepInputs(0.0, at_slot(mission, 1), (peer_msg(mission, 2, 0.0),))
    s1, o1 = step(state, inputs)
    s2, o2 = step(state, inputs)
    assert s1 == s2
    assert np.array_equal(o1.setpoint.pos_ned_m, o2.setpoint.pos_ned_m)
    assert o1.state_msg == o2.state_msg
    assert state.peers == {}, "the input state is not modified"


def test_waits_in_form_up_until_every_peer_is_ready(mission):
    state = initial_state(mission, 1)
    state, out = step(state, StepInputs(0.0, at_slot(mission, 1), (peer_msg(mission, 2, 0.0),)))
    assert out.diagnostics.phase is Phase.FORM_UP and state.go_time_s is None
    not_ready = peer_msg(mission, 3, 0.1, ready=False)
    state, out = step(state, StepInputs(0.1, at_slot(mission, 1), (not_ready,)))
    assert state.go_time_s is None
    state, out = step(state, StepInputs(0.2, at_slot(mission, 1), (peer_msg(mission, 3, 0.2),)))
    assert state.go_time_s == pytest.approx(0.2 + mission.go_delay_s)
    assert out.state_msg.go_time_s == state.go_time_s
    assert out.diagnostics.phase is Phase.FORM_UP
    state, out = step(state, StepInputs(1.2, at_slot(mission, 1)))
    assert out.diagnostics.phase is Phase.CRUISE


def test_adopts_the_earliest_departure_time_heard(mission):
    state = initial_state(mission, 2)
    msgs = (peer_msg(mission, 1, 0.0, go_time=5.0), peer_msg(mission, 3, 0.0, go_time=4.0))
    state, _ = step(state, StepInputs(0.0, at_slot(mission, 2), msgs))
    assert state.go_time_s == 4.0


def test_cruise_setpoint_is_the_slot_on_the_moving_reference(mission):
    state = initial_state(mission, 3)
    msgs = (peer_msg(mission, 1, 9.9, go_time=0.0), peer_msg(mission, 2, 9.9))
    state, out = step(state, StepInputs(10.0, at_slot(mission, 3), msgs))
    ref, vel = mission.route.reference(10.0)
    expected = mission.tshape(ref).slot_ne_m(2)
    assert np.allclose(out.setpoint.pos_ned_m[:2], expected)
    assert out.setpoint.pos_ned_m[2] == -mission.altitude_m
    assert np.allclose(out.setpoint.vel_ned_m_s[:2], vel)
    assert out.setpoint.yaw_rad == pytest.approx(mission.heading_rad)
    assert out.diagnostics.leader_id == 1


def test_older_peer_messages_do_not_replace_newer_ones(mission):
    state = initial_state(mission, 1)
    new, old = peer_msg(mission, 2, 2.0), peer_msg(mission, 2, 1.0, ready=False)
    state, _ = step(state, StepInputs(2.0, at_slot(mission, 1), (new, old)))
    assert state.peers[2] == new


def test_vehicle_id_out_of_range(mission):
    with pytest.raises(ValueError, match=r"outside 1\.\.3"):
        initial_state(mission, 4)


def test_malformed_messages_are_dropped_and_counted_not_raised(mission):
    import math

    from tests.unit.perception_helpers import detection

    state = initial_state(mission, 1)
    bad = (
        detection((0, 0), (10, 0), math.nan, sender_id=2),
        detection((0, 0), (10, 0), 0.0, sender_id=9),
        b"\x00garbage",
        None,
    )
    state, out = step(state, StepInputs(0.1, at_slot(mission, 1), bad))
    assert out.diagnostics.dropped == {"non_finite": 1, "unknown_sender": 1, "unknown_type": 2}
    assert state.peers == {} and state.tracker.tracks == ()


def test_a_peer_gone_silent_stays_a_hazard_where_it_stopped(mission):
    """Peer 1 was last heard 8 s ago, hovering 2.5 m ahead of vehicle 3 on its way: the
    safety filter keeps clear of it although the peer is out of the swarm's decisions."""
    state = initial_state(mission, 3)
    own = at_slot(mission, 3)
    ahead = own.pos_ned_m + 2.5 * np.append(mission.route.direction_ne, 0.0)
    silent = StateMsg(
        sender_id=1, t_s=2.0, pos_ned_m=tuple(ahead), vel_ned_m_s=(0.0, 0.0, 0.0),
        phase="cruise", slot=0, ready=True, go_time_s=0.0,
    )  # fmt: skip
    state, _ = step(state, StepInputs(2.0, own, (silent,)))
    state, out = step(state, StepInputs(10.0, own, (peer_msg(mission, 2, 9.9),)))
    assert out.diagnostics.peers_known == 1  # the silent peer is left out of decisions
    assert out.diagnostics.safety_active
    toward = float(out.setpoint.vel_ned_m_s[:2] @ mission.route.direction_ne)
    assert toward <= 0.5  # it does not fly on into the hovering vehicle


def _reforming(mission, behind_m, t=30.0):
    """Vehicle 1 re-forming ``behind_m`` behind its slot (and 6 m off its lane), its peers
    in their slots, ``t`` s after departure, and the inputs of its next tick."""
    state = msgspec.structs.replace(
        initial_state(mission, 1), phase=Phase.REFORM, go_time_s=0.0, last_t_s=t - 0.05
    )
    ref, vel = mission.route.reference(t)
    u = mission.route.direction_ne
    across = np.array([-u[1], u[0]])
    slot = mission.tshape(ref).slot_ne_m(0)
    own = slot - behind_m * u + 6.0 * across
    peers = []
    for vid in (2, 3):
        ne = mission.tshape(ref).slot_ne_m(vid - 1)
        peers.append(StateMsg(
            sender_id=vid, t_s=t, pos_ned_m=(ne[0], ne[1], -mission.altitude_m),
            vel_ned_m_s=(vel[0], vel[1], 0.0), phase="reform", slot=vid - 1, ready=False,
            go_time_s=0.0,
        ))  # fmt: skip
    v = np.append(vel, 0.0)
    own_state = VehicleState(np.array([own[0], own[1], -mission.altitude_m]), v)
    return state, StepInputs(t, own_state, tuple(peers))


def test_at_top_speed_cruise_the_reference_gives_way_to_a_vehicle_left_behind(mission):
    """Cruising at its top speed, a vehicle 10 m behind its slot after a plan can never
    catch up: the reference (the same for every vehicle: it goes by their states) stops for
    it instead of running on, and the vehicle turns back to its lane at a shallow angle.
    With twice the cruise speed to spare it catches up, and the reference runs on."""
    at_top = dataclasses.replace(mission, max_speed_m_s=mission.route.cruise_speed_m_s)
    state, inputs = _reforming(at_top, 10.0)
    new, out = step(state, inputs)
    assert new.lag_s == pytest.approx(0.05)  # the route clock stood still this tick
    ref_now, _ = at_top.route.reference(inputs.t_s - new.lag_s)
    assert np.allclose(out.diagnostics.reference_ne_m, ref_now)
    # Back to the lane at no more than the top speed's share left over (and 15° at least):
    u = at_top.route.direction_ne
    error = out.setpoint.pos_ned_m[:2] - inputs.own.pos_ned_m[:2]
    across = abs(float(error @ np.array([-u[1], u[0]])))
    assert across * at_top.safety.position_gain <= 2.0 * math.sin(math.radians(15.0)) + 1e-9

    state, inputs = _reforming(mission, 10.0)
    new, out = step(state, inputs)
    assert new.lag_s == 0.0


def test_the_safety_filter_keeps_an_uncertain_tracks_obstacle_further_off_up_to_a_cap():
    """A track no sensor has refreshed for seconds is predicted with a growing deviation;
    the filter adds 2 σ of it to the distance kept, at most 1 m: a vehicle 0.8 m outside
    the sharp track's barrier closes in on a sharp track and backs off from a vague one;
    1.2 m outside, it closes in on both."""
    from flightsw.core.agent import _safety_filter
    from flightsw.core.tracking import Track

    mission = Mission.from_scenario(load_scenario(SCENARIOS / "demo_v3.toml"))
    u = mission.route.direction_ne
    state = initial_state(mission, 1)
    barrier = 3.0 + mission.min_separation_m + mission.safety.margin_m
    toward = {}
    for outside in (0.8, 1.2):
        for sigma in (0.05, 5.0):
            pos = (barrier + outside) * u
            P = np.diag([sigma**2, sigma**2, 0.01, 0.01])
            track = Track(1, np.array([*pos, 0.0, 0.0]), P, 10.0, 0.0, 0.0, 50, True, 3.0, 1)
            _, vel, _ = _safety_filter(
                state, (0.0, 0.0), (0.0, 0.0), 10.0 * u, 2.0 * u, {}, [track], 10.0
            )
            toward[outside, sigma] = float(vel @ u)
    assert toward[0.8, 0.05] > 0.0 >= toward[0.8, 5.0]
    assert toward[1.2, 5.0] > 0.0


def test_the_safety_filter_keeps_three_sigma_of_position_error():
    """With 0.3 m position error per vehicle, the filter keeps 3 σ of the two vehicles'
    difference beyond the separation (1.27 m): a vehicle closing on a hovering peer 3.2 m
    ahead backs off; with exact positions (0.5 m margin) it may close in."""
    from flightsw.core.agent import _safety_filter
    from flightsw.overrides import apply_overrides

    scenario = load_scenario(SCENARIOS / "demo_v3.toml")
    toward = {}
    for sigma in (0.0, 0.3):
        mission = Mission.from_scenario(
            apply_overrides(scenario, [f"swarm.position_sigma_m={sigma}"])
        )
        relative = math.sqrt(2.0) * sigma
        assert mission.safety.margin_m == pytest.approx(max(0.5, 3 * relative))
        u = mission.route.direction_ne
        peer = StateMsg(
            sender_id=2, t_s=10.0, pos_ned_m=(3.2 * u[0], 3.2 * u[1], -10.0),
            vel_ned_m_s=(0.0, 0.0, 0.0), phase="reform", slot=1, ready=False, go_time_s=0.0,
        )  # fmt: skip
        state = initial_state(mission, 1)
        _, vel, active = _safety_filter(
            state, (0.0, 0.0), (0.0, 0.0), 10.0 * u, 2.0 * u, {2: peer}, [], 10.0
        )
        assert active
        toward[sigma] = float(vel @ u)
    assert toward[0.3] <= 0.0 < toward[0.0]
