"""Fuzzing the wire: hostile bytes and hostile JSON never raise out of the decoders or the
checks, what the checks accept is sane, and no accepted message makes ``step`` raise.

Bounded for CI (a few hundred examples per target, derandomised); ``make fuzz`` runs the
same properties for longer.
"""

from __future__ import annotations

import math

import msgspec
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flightsw.core.agent import Mission, StepInputs, VehicleState, initial_state, step
from flightsw.core.messages import DetectionMsg, ObstacleEstimate, PlanMsg, StateMsg
from flightsw.core.validate import (
    MAX_ABS_POSITION_M,
    MAX_ABS_TIME_S,
    MAX_SPEED_M_S,
    check_message,
)
from flightsw.scenario_file import load_scenario
from flightsw.wire import (
    AgentStatusMsg,
    CommandMsg,
    Rejected,
    decode_command,
    decode_peer,
    decode_status,
    encode,
)
from tests.conftest import SCENARIOS
from tests.unit.fuzz_settings import EXAMPLES, FUZZ

SWARM = 3
OWN = 1

SAMPLES = [
    StateMsg(sender_id=2, t_s=3.0, pos_ned_m=(1.0, 2.0, -10.0), vel_ned_m_s=(2.0, 0.0, 0.0),
             phase="cruise", slot=1, ready=True, go_time_s=1.0),
    DetectionMsg(sender_id=2, seq=4, t_s=3.0, observer_ne_m=(0.0, 1.0),
                 observer_vel_ne_m_s=(0.0, 2.0), range_m=12.0, bearing_rad=0.3,
                 left_edge_rad=0.2, right_edge_rad=0.4),
    PlanMsg(sender_id=2, proposer_id=2, epoch=1, score=3.5, t0_s=4.0, step_s=0.5,
            vehicle_ids=(1, 2, 3),
            waypoints_ne_m=(((0.0, 0.0), (0.0, 1.0)), ((5.0, 0.0), (5.0, 1.0)),
                            ((-5.0, 0.0), (-5.0, 1.0))),
            obstacle_ne_m=(0.0, 30.0), obstacle_vel_ne_m_s=(0.0, -1.0), obstacle_radius_m=3.0),
    PlanMsg(sender_id=3, proposer_id=3, epoch=2, score=4.5, t0_s=4.0, step_s=0.5,
            vehicle_ids=(1, 3), waypoints_ne_m=(((0.0, 0.0), (0.0, 1.0)), ((5.0, 0.0), (5.0, 1.0))),
            obstacle_ne_m=(0.0, 30.0), obstacle_vel_ne_m_s=(0.0, -1.0), obstacle_radius_m=3.0,
            more_obstacles=(ObstacleEstimate(ne_m=(8.0, 40.0), vel_ne_m_s=(1.0, 0.0),
                                             radius_m=2.0, uncertainty_margin_m=0.5),)),
    CommandMsg(seq=7, command="land", sent_unix_s=1.7e9),
    AgentStatusMsg(sender_id=2, t_unix_s=1.7e9, stage="mission"),
]  # fmt: skip

json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**70), 2**70) | st.text(max_size=20)
    | st.floats(allow_nan=False, allow_infinity=False) | st.sampled_from([1e308, -1e308, 1e-320]),
    lambda inner: st.lists(inner, max_size=6) | st.dictionaries(st.text(max_size=8), inner,
                                                               max_size=6),
    max_leaves=30,
)  # fmt: skip


def _numeric_leaves(value, path=()):
    """Paths to every number in a decoded JSON value."""
    if isinstance(value, bool):
        return []
    if isinstance(value, int | float):
        return [path]
    items = (
        value.items()
        if isinstance(value, dict)
        else enumerate(value)
        if isinstance(value, list)
        else ()
    )
    return [leaf for k, v in items for leaf in _numeric_leaves(v, (*path, k))]  # fmt: skip


wild_numbers = st.floats(width=64, allow_nan=False, allow_infinity=False) | st.sampled_from(
    [0.0, -0.0, 1e308, -1e308, 1e9, -1e9, 1e-320, 2**63, -(2**63), 10**30]
)


@st.composite
def mutated(draw) -> bytes:
    """A valid message with one number set to any value, one field (or one nested element)
    replaced by any JSON value, a list cut short, a field dropped, or a field added."""
    raw = msgspec.json.decode(encode(draw(st.sampled_from(SAMPLES + SAMPLES[2:3]))))
    how = draw(st.sampled_from(["number", "number", "replace", "drop", "add", "nested", "cut"]))
    lists = sorted(k for k, v in raw.items() if isinstance(v, list) and v)
    key = draw(st.sampled_from(lists if how in ("nested", "cut") and lists else sorted(raw)))
    if how == "number":
        *where, last = draw(st.sampled_from(_numeric_leaves(raw)))
        holder = raw
        for k in where:
            holder = holder[k]
        holder[last] = draw(wild_numbers)
    elif how == "replace":
        raw[key] = draw(json_values)
    elif how == "drop":
        raw.pop(key)
    elif how == "add":
        raw[draw(st.text(max_size=8))] = draw(json_values)
    elif isinstance(raw[key], list) and raw[key]:
        i = draw(st.integers(0, len(raw[key]) - 1))
        if how == "cut":
            del raw[key][i]
        else:
            raw[key][i] = draw(json_values)
    return msgspec.json.encode(raw)


DECODERS = (decode_peer, decode_command, decode_status)


@FUZZ
@given(st.binary(max_size=2000))
def test_any_bytes_decode_to_a_message_or_a_rejection(payload):
    for decode in DECODERS:
        assert isinstance(decode(payload), Rejected | msgspec.Struct)


@settings(FUZZ, max_examples=3 * EXAMPLES)
@given(mutated())
def test_any_json_decodes_to_a_message_or_a_rejection_and_the_checks_never_raise(payload):
    for decode in DECODERS:
        msg = decode(payload)
        assert isinstance(msg, Rejected | msgspec.Struct)
        if isinstance(msg, StateMsg | DetectionMsg | PlanMsg):
            reason = check_message(msg, SWARM, OWN)
            assert reason is None or isinstance(reason, str)
            if reason is None:
                assert_sane(msg)


def assert_sane(msg: StateMsg | DetectionMsg | PlanMsg) -> None:
    """What an accepted message promises the decision code."""
    assert 1 <= msg.sender_id <= SWARM and msg.sender_id != OWN
    assert abs(msg.t0_s if isinstance(msg, PlanMsg) else msg.t_s) <= MAX_ABS_TIME_S
    if isinstance(msg, StateMsg):
        assert all(math.isfinite(x) for x in (*msg.pos_ned_m, *msg.vel_ned_m_s, msg.t_s))
        assert max(abs(x) for x in msg.pos_ned_m) <= MAX_ABS_POSITION_M
        assert math.hypot(*msg.vel_ned_m_s) <= MAX_SPEED_M_S
    elif isinstance(msg, DetectionMsg):
        assert math.isfinite(msg.range_m) and msg.range_m > 0.0
    else:
        wps = np.asarray(msg.waypoints_ne_m, dtype=float)
        assert wps.ndim == 3 and np.isfinite(wps).all() and msg.step_s > 0.0
        assert len(set(msg.vehicle_ids)) == len(msg.vehicle_ids) == len(wps)


MISSION = Mission.from_scenario(load_scenario(SCENARIOS / "demo_v3.toml"))


@pytest.mark.filterwarnings("error::RuntimeWarning")  # no overflow from what was accepted
@settings(FUZZ, max_examples=max(50, EXAMPLES // 4))
@given(st.lists(mutated(), min_size=1, max_size=4), st.floats(0.0, 100.0))
def test_no_accepted_message_makes_step_raise(payloads, t_s):
    messages = []
    for payload in payloads:
        msg = decode_peer(payload)
        if not isinstance(msg, Rejected):
            messages.append(msg)
    state = initial_state(MISSION, OWN)
    own = VehicleState(np.array([0.0, 0.0, -10.0]), np.zeros(3))
    for k in range(3):  # the message, then two ticks of whatever it left behind
        inputs = StepInputs(t_s=t_s + 0.05 * k, own=own, messages=tuple(messages) if k == 0 else ())
        state, out = step(state, inputs)
        assert np.isfinite(out.setpoint.pos_ned_m).all()
