"""A recorded full-stack flight replays to the same outputs (pyulog's golden outputs).

``tests/data/golden_demo_v3_agent1.mcap`` is what vehicle 1's ``flightsw agent`` wrote in
the first 19 s of ``demo_v3`` on the full stack (mock PX4 through MAVSDK, peers over Zenoh):
the obstacle's detection, the plan and the start of the avoidance. When the log format or
``step`` changes on purpose, record it again with ``python -m tools.make_golden_log``.
"""

from __future__ import annotations

import dataclasses
import json

import msgspec
import numpy as np
import pytest
from mcap.reader import make_reader

from flightsw.core.agent import Phase
from flightsw.core.messages import DetectionMsg, PlanMsg, StateMsg
from flightsw.flightlog import POSE_TOPIC, SCENE_TOPIC, FlightLog, read_flight_log
from flightsw.replay import replay
from tests.conftest import ROOT

GOLDEN = ROOT / "tests" / "data" / "golden_demo_v3_agent1.mcap"


@pytest.fixture(scope="module")
def golden() -> FlightLog:
    return read_flight_log(GOLDEN)


def test_the_golden_log_is_a_closed_full_stack_flight_through_an_encounter(golden):
    assert GOLDEN.stat().st_size < 400_000
    assert not golden.truncated
    assert golden.header.scenario.name == "demo_v3"
    assert golden.header.vehicle_id == 1
    kinds = [e.kind for e in golden.events]
    # The agent runtime's own events: the start command as heard, then the start itself.
    assert kinds[:4] == ["connected", "offboard", "command", "start"]
    messages = [m for inputs, _ in golden.ticks for m in inputs.messages]
    assert any(isinstance(m, StateMsg) and m.sender_id != 1 for m in messages)
    assert any(isinstance(m, PlanMsg) and m.sender_id != 1 for m in messages)
    assert any(isinstance(m, DetectionMsg) and m.sender_id != 1 for m in messages)
    assert any(inputs.detections for inputs, _ in golden.ticks)
    assert any(inputs.own_plan is not None for inputs, _ in golden.ticks)
    diags = golden.diagnostics
    assert any(d.plan_epoch > 0 for d in diags)
    assert {Phase.CRUISE, Phase.AVOID} <= {d.phase for d in diags}
    # Real time: ticks are not evenly spaced as in the fast simulator.
    dt = np.diff([inputs.t_s for inputs, _ in golden.ticks])
    assert dt.std() > 1e-5


def test_the_golden_log_replays_identical(golden):
    result = replay(golden)
    assert result.identical, result.describe()
    assert result.ticks_compared == len(golden.ticks) > 300


def test_a_changed_logged_output_is_found_at_its_tick(golden):
    """The comparison can fail: a logged setpoint moved by 1 mm in the middle of the
    avoidance is reported at that tick and that field."""
    k = next(i for i, d in enumerate(golden.diagnostics) if d.phase is Phase.AVOID) + 5
    inputs, out = golden.ticks[k]
    sp = out.setpoint
    moved = msgspec.structs.replace(sp, pos_ned_m=sp.pos_ned_m + np.array([0.0, 1e-3, 0.0]))
    ticks = list(golden.ticks)
    ticks[k] = (inputs, msgspec.structs.replace(out, setpoint=moved))
    result = replay(dataclasses.replace(golden, ticks=ticks))
    assert not result.identical
    assert result.divergence.tick == k
    assert result.divergence.difference.path == "setpoint.pos_ned_m[1]"


def test_a_window_replays_from_the_whole_prefix(golden):
    t0 = next(i.t_s for i, o in golden.ticks if o.diagnostics.plan_epoch > 0)
    result = replay(golden, t_from=t0, t_to=t0 + 2.0)
    assert result.identical, result.describe()
    assert result.ticks_replayed > result.ticks_compared > 30


def _undeclared(schema: dict, value: object, path: str = "") -> list[str]:
    """Keys of ``value`` that ``schema`` does not declare, anywhere inside it."""
    out = []
    if isinstance(value, dict) and "properties" in schema:
        for key, v in value.items():
            if key not in schema["properties"]:
                out.append(f"{path}.{key}")
            else:
                out += _undeclared(schema["properties"][key], v, f"{path}.{key}")
    elif isinstance(value, list) and "items" in schema:
        for v in value[:1]:
            out += _undeclared(schema["items"], v, f"{path}[]")
    return out


def test_the_foxglove_schemas_declare_every_field_written():
    """Foxglove reads a JSON channel's fields from its schema: nothing written is left out."""
    undeclared = set()
    with open(GOLDEN, "rb") as f:
        reader = make_reader(f)
        for schema, _, message in reader.iter_messages(topics=[POSE_TOPIC, SCENE_TOPIC]):
            undeclared.update(_undeclared(json.loads(schema.data), json.loads(message.data)))
    assert not undeclared


def test_the_foxglove_messages_fit_their_logged_schemas():
    """Every pose and scene message validates against the schema its channel declares
    (the subset of the published foxglove.PoseInFrame / foxglove.SceneUpdate we write)."""
    jsonschema = pytest.importorskip("jsonschema")
    seen = {POSE_TOPIC: 0, SCENE_TOPIC: 0}
    validators = {}
    with open(GOLDEN, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(topics=list(seen)):
            if channel.topic not in validators:
                assert schema.encoding == "jsonschema" and channel.message_encoding == "json"
                validators[channel.topic] = jsonschema.Draft202012Validator(json.loads(schema.data))
            validators[channel.topic].validate(json.loads(message.data))
            seen[channel.topic] += 1
    assert seen[POSE_TOPIC] == seen[SCENE_TOPIC] > 300
