"""Flight logs: what the writer writes, the reader returns equal; a killed writer leaves a
readable file; the channels open in Foxglove's terms."""

from __future__ import annotations

import copy
import dataclasses
import math
import os
import signal
import subprocess
import sys

import msgspec
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from mcap.reader import make_reader

import flightsw.flightlog as flightlog
from flightsw.core.agent import (
    Diagnostics,
    Phase,
    Setpoint,
    StepInputs,
    StepOutputs,
    VehicleState,
)
from flightsw.core.messages import DetectionMsg, ObstacleEstimate, PlanMsg, StateMsg
from flightsw.core.planner import PlanRequest
from flightsw.flightlog import (
    FlightLogWriter,
    ManualClock,
    UnknownMessage,
    codec,
    decoder,
    encoder,
    read_flight_log,
)
from flightsw.replay import first_difference
from flightsw.scenario_file import load_scenario
from flightsw.wire import CommandMsg, Rejected
from sitl import fastsim
from sitl.fastsim import FastSimOptions, run_fast
from tests.conftest import ROOT, SCENARIOS

START_NS = 1_700_000_000_000_000_000


def demo_scenario(time_limit_s: float):
    scenario = load_scenario(SCENARIOS / "demo_v3.toml")
    mission = msgspec.structs.replace(scenario.mission, time_limit_s=time_limit_s)
    return msgspec.structs.replace(scenario, mission=mission)


def _state(sender: int, t: float, **kw) -> StateMsg:
    fields = dict(
        sender_id=sender, t_s=t, pos_ned_m=(1.0, 2.0, -10.0), vel_ned_m_s=(0.5, 0.0, 0.0),
        phase="cruise", slot=sender - 1, ready=True, go_time_s=2.5,
    )  # fmt: skip
    return StateMsg(**{**fields, **kw})


def synthetic_tick(k: int) -> tuple[StepInputs, StepOutputs]:
    """A tick with awkward values: NaN and infinities, odd floats, foreign objects."""
    t = k * 0.05
    plan = PlanMsg(
        sender_id=2, proposer_id=2, epoch=1, score=12.5, t0_s=t + 1.0, step_s=1.5,
        vehicle_ids=(1, 2), waypoints_ne_m=(((0.0, 1.0), (0.5, 2.0)), ((3.0, 1.0), (3.0, 2.5))),
        obstacle_ne_m=(10.0, 40.0), obstacle_vel_ne_m_s=(0.0, -1.0), obstacle_radius_m=3.0,
        more_obstacles=(ObstacleEstimate(ne_m=(20.0, 45.0), vel_ne_m_s=(1.0, 0.0), radius_m=2.0),),
    )  # fmt: skip
    det = DetectionMsg(
        sender_id=1, seq=k, t_s=t, observer_ne_m=(0.1, 0.2), observer_vel_ne_m_s=(0.0, 2.0),
        range_m=12.0, bearing_rad=0.3, left_edge_rad=0.2, right_edge_rad=0.4,
    )  # fmt: skip
    messages = (
        _state(2, t, go_time_s=None),
        _state(3, t, pos_ned_m=(math.nan, math.inf, -math.inf), go_time_s=math.nan),
        det,
        plan,
        CommandMsg(seq=1, command="hold"),
        Rejected("malformed"),
    )
    inputs = StepInputs(
        t_s=t,
        own=VehicleState(np.array([0.1 + 0.2, -0.0, -10.0]), np.array([5e-324, 1e308, 0.0])),
        messages=messages,
        detections=(det,),
        own_plan=plan if k % 2 else None,
    )
    request = PlanRequest(
        proposer_id=1, epoch=2, t0_s=t + 1.0, heading_rad=math.pi / 2, reference_ne_m=(0.0, 5.0),
        vehicle_ids=(1, 2, 3), vehicles_ne_m=((0.0, 1.0), (2.0, 3.0), (4.0, 5.0)),
        obstacle_ne_m=(1.0, 30.0), obstacle_vel_ne_m_s=(0.0, -1.0), obstacle_radius_m=3.0,
        uncertainty_margin_m=0.5, min_separation_m=2.0, cruise_speed_m_s=2.0,
        max_speed_m_s=4.0, seed=123, more_obstacles=plan.more_obstacles,
    )  # fmt: skip
    diagnostics = Diagnostics(
        phase=Phase.CRUISE, leader_id=1, slot=0, slot_error_m=0.25, reference_ne_m=(0.0, t),
        d_rms_m=math.nan, peers_known=2, dropped={"non_finite": k, "unknown_type": 2 * k},
        plan_epoch=1, plan_proposer=2,
    )  # fmt: skip
    outputs = StepOutputs(
        setpoint=Setpoint(np.array([0.0, t, -10.0]), np.array([0.0, 2.0, 0.0]), math.pi / 2),
        state_msg=_state(1, t),
        diagnostics=diagnostics,
        plan_request=request if k % 3 == 0 else None,
        plans=(plan,),
    )
    return inputs, outputs


def test_synthetic_ticks_round_trip_exactly(tmp_path):
    path = tmp_path / "v1.mcap"
    clock = ManualClock(START_NS)
    ticks = [synthetic_tick(k) for k in range(6)]
    scenario = demo_scenario(30.0)
    with FlightLogWriter(
        path, scenario=scenario, vehicle_id=1, scenario_toml="# toml\n", clock_ns=clock
    ) as log:
        for inputs, outputs in ticks:
            clock.ns += 50_000_000
            log.tick(inputs, outputs)
        log.event("fault", "link lost", link="mavlink", since_s=math.inf, pos=np.array([1.0]))
    got = read_flight_log(path)
    assert not got.truncated
    assert got.header.scenario == scenario
    assert got.header.vehicle_id == 1
    assert got.header.scenario_toml == "# toml\n"
    assert got.header.log_format_version == flightlog.LOG_FORMAT_VERSION
    assert len(got.ticks) == len(ticks)
    for k, (want, have) in enumerate(zip(ticks, got.ticks, strict=True)):
        inputs, outputs = want
        wanted_inputs = msgspec.structs.replace(
            inputs,
            # Foreign objects come back as what they were to step: not a message it knows.
            messages=(*inputs.messages[:4], CommandMsg(seq=1, command="hold"), have[0].messages[5]),
        )
        assert first_difference(wanted_inputs, have[0]) is None, k
        assert first_difference(outputs, have[1]) is None, k
    assert got.tick_log_time_ns[0] == START_NS + 50_000_000
    # Exact to the bit: signed zero, subnormal, NaN
    own = got.ticks[0][0].own
    assert math.copysign(1.0, own.pos_ned_m[1]) == -1.0
    assert own.vel_ned_m_s[0] == 5e-324 and own.pos_ned_m[0] == 0.1 + 0.2
    assert math.isnan(got.diagnostics[0].d_rms_m)
    opaque = got.ticks[0][0].messages[5]
    assert isinstance(opaque, UnknownMessage) and opaque.class_name == "flightsw.wire.Rejected"
    assert got.ticks[0][0].messages[1].go_time_s != got.ticks[0][0].messages[1].go_time_s
    (event,) = got.events
    assert (event.kind, event.text, event.t_s) == ("fault", "link lost", 0.25)
    assert event.fields == {"link": "mavlink", "since_s": "Infinity", "pos": [1.0]}


@given(
    st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=8, max_size=8),
    st.one_of(st.none(), st.floats(allow_nan=True, allow_infinity=True)),
)
def test_any_float_survives_json(values, go_time):
    msg = _state(2, values[0], pos_ned_m=tuple(values[1:4]), vel_ned_m_s=tuple(values[4:7]),
                 go_time_s=go_time)  # fmt: skip
    data = msgspec.json.encode(encoder(StateMsg)(msg))
    back = decoder(StateMsg)(msgspec.json.decode(data))
    assert first_difference(msg, back) is None
    for a, b in zip(msgspec.structs.astuple(msg), msgspec.structs.astuple(back), strict=True):
        if isinstance(a, float):
            assert math.copysign(1.0, a) == math.copysign(1.0, b)


def test_serialisation_follows_the_dataclass_fields():
    """A field added to a logged dataclass is written and read back without a change."""

    @dataclasses.dataclass(frozen=True)
    class Extended:
        arrays: tuple[np.ndarray, ...]
        by_id: dict[int, float]
        phase: Phase
        maybe: Setpoint | None = None

    value = Extended((np.arange(3.0), np.array([math.nan])), {3: -math.inf}, Phase.AVOID,
                     Setpoint(np.zeros(3), np.ones(3), 0.5))  # fmt: skip
    back = decoder(Extended)(msgspec.json.decode(msgspec.json.encode(encoder(Extended)(value))))
    assert first_difference(value, back) is None
    schema = flightlog.json_schema(Extended)
    assert list(schema["properties"]) == ["arrays", "by_id", "phase", "maybe"]
    tick = codec._tick_schema(Diagnostics, "d")
    want = {"tick", "t_s"} | {f.name for f in msgspec.structs.fields(Diagnostics)}
    assert set(tick["properties"]) == want


def test_channels_carry_json_schemas_foxglove_reads(tmp_path):
    path = tmp_path / "v1.mcap"
    with FlightLogWriter(path, scenario=demo_scenario(30.0), vehicle_id=1) as log:
        log.tick(*synthetic_tick(1))
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        channels = {c.topic: c for c in summary.channels.values()}
        schemas = {s.id: s for s in summary.schemas.values()}
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        messages = {c.topic: msgspec.json.decode(m.data) for _, c, m in reader.iter_messages()}
    assert set(channels) == {
        "/flightsw/header", "/flightsw/step/inputs", "/flightsw/step/outputs",
        "/flightsw/diagnostics", "/flightsw/events", "/flightsw/pose", "/flightsw/scene",
    }  # fmt: skip
    for channel in channels.values():
        schema = schemas[channel.schema_id]
        assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
        assert "$ref" not in schema.data.decode()  # inlined: Foxglove does not follow refs
    assert schemas[channels["/flightsw/pose"].schema_id].name == "foxglove.PoseInFrame"
    assert schemas[channels["/flightsw/scene"].schema_id].name == "foxglove.SceneUpdate"
    assert meta["flightsw"]["vehicle_id"] == "1"
    assert msgspec.json.decode(meta["flightsw"]["scenario_json"])["name"] == "demo_v3"
    pose = messages["/flightsw/pose"]
    # ENU: x east, y north, z up; heading east (NED yaw pi/2) is ENU yaw 0
    assert pose["frame_id"] == "swarm"
    assert pose["pose"]["position"] == {"x": -0.0, "y": 0.1 + 0.2, "z": 10.0}
    assert pose["pose"]["orientation"]["w"] == pytest.approx(1.0)
    entities = {e["id"]: e for e in messages["/flightsw/scene"]["entities"]}
    # a peer with a non-finite position is not drawn
    assert {"own", "peer/2", "setpoint"} <= set(entities) and "peer/3" not in entities
    diag = messages["/flightsw/diagnostics"]
    assert diag["d_rms_m"] == "NaN" and diag["phase"] == "cruise" and diag["tick"] == 0


@pytest.fixture(scope="module")
def recorded_flight(tmp_path_factory):
    """A short fast-sim flight of demo_v3 past the obstacle's detection and the plan, with
    the ticks the writer was given (deep copies)."""
    seen: dict[int, list] = {}

    class Recording(FlightLogWriter):
        def tick(self, inputs, outputs):
            seen.setdefault(self.vehicle_id, []).append(copy.deepcopy((inputs, outputs)))
            super().tick(inputs, outputs)

    log_dir = tmp_path_factory.mktemp("flight")
    patch = pytest.MonkeyPatch()
    patch.setattr(fastsim, "FlightLogWriter", Recording)
    try:
        run_fast(demo_scenario(17.0), FastSimOptions(log_dir=log_dir))
    finally:
        patch.undo()
    return log_dir, seen


def test_fast_sim_flight_round_trips_exactly(recorded_flight):
    log_dir, seen = recorded_flight
    got = read_flight_log(log_dir / "vehicle2.mcap")
    assert not got.truncated and got.header.vehicle_id == 2
    assert len(got.ticks) == len(seen[2]) == 341
    for k, (want, have) in enumerate(zip(seen[2], got.ticks, strict=True)):
        assert first_difference(want, have) is None, k
    # the flight covers what matters: peers' messages, detections, tracks, a plan
    assert any(i.messages for i, _ in got.ticks)
    assert any(d.tracks for d in got.diagnostics)
    assert any(o.plan_request is not None for _, o in got.ticks) or any(
        i.own_plan is None and any(isinstance(m, PlanMsg) for m in i.messages) for i, _ in got.ticks
    )
    assert got.tick_log_time_ns[:2] == [0, 50_000_000]


def test_torn_files_read_up_to_the_last_complete_record(recorded_flight, tmp_path):
    log_dir, _ = recorded_flight
    data = (log_dir / "vehicle1.mcap").read_bytes()
    full = read_flight_log(log_dir / "vehicle1.mcap")
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:600])  # inside the header: nothing to read
    with pytest.raises(flightlog.FlightLogError):
        read_flight_log(cut)
    counts = []
    for size in np.linspace(len(data) // 20, len(data) - 1, 25).astype(int):
        cut.write_bytes(data[:size])
        got = read_flight_log(cut)
        assert got.truncated
        n = len(got.ticks)
        for k in range(0, n, max(1, n // 5)):
            assert first_difference(full.ticks[k], got.ticks[k]) is None
        counts.append(n)
    assert counts == sorted(counts) and counts[-1] > 0 and counts[-1] <= len(full.ticks)


def test_one_channel_is_read_alone_closed_or_torn(recorded_flight, tmp_path):
    """``read_channels`` gives the same diagnostics as the whole reader, in tick order, and
    of a torn file those up to its last complete record."""
    log_dir, _ = recorded_flight
    path = log_dir / "vehicle1.mcap"
    full = read_flight_log(path)
    got = flightlog.read_channels(path, [flightlog.DIAGNOSTICS_TOPIC])
    rows = [raw for _ns, raw in got.messages[flightlog.DIAGNOSTICS_TOPIC]]
    assert not got.truncated and len(rows) == len(full.ticks)
    assert [r["tick"] for r in rows] == list(range(len(rows)))
    assert rows[-1]["t_s"] == pytest.approx(full.ticks[-1][0].t_s)
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    torn = flightlog.read_channels(cut, [flightlog.DIAGNOSTICS_TOPIC, flightlog.HEADER_TOPIC])
    assert torn.truncated and len(torn.messages[flightlog.HEADER_TOPIC]) == 1
    assert 0 < len(torn.messages[flightlog.DIAGNOSTICS_TOPIC]) < len(rows)
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"hello world, this is not MCAP")
    with pytest.raises(flightlog.FlightLogError):
        flightlog.read_channels(junk, [flightlog.DIAGNOSTICS_TOPIC])


def test_not_a_flight_log(tmp_path):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"hello world, this is not MCAP")
    with pytest.raises(flightlog.FlightLogError):
        read_flight_log(junk)
    with pytest.raises(flightlog.FlightLogError):
        read_flight_log(tmp_path / "missing.mcap")


_CHILD = """
import sys, time
from flightsw.flightlog import FlightLogWriter
from tests.unit.test_flightlog import demo_scenario, synthetic_tick
writer = FlightLogWriter(sys.argv[1], scenario=demo_scenario(30.0), vehicle_id=1)
k = 0
next_s = time.monotonic()
while True:
    writer.tick(*synthetic_tick(k))
    k += 1
    print(k, flush=True)
    next_s += 0.05
    time.sleep(max(0.0, next_s - time.monotonic()))
"""


def test_a_killed_writer_leaves_a_readable_log(tmp_path):
    """SIGKILL at 20 Hz after 1.5 s: the file holds every tick up to the last flush, and the
    last flush is less than a second old."""
    path = tmp_path / "killed.mcap"
    child = subprocess.Popen(
        [sys.executable, "-c", _CHILD, str(path)],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    try:
        written = 0
        assert child.stdout is not None
        for line in child.stdout:
            written = int(line)
            if written >= 30:
                break
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=10)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    assert child.returncode == -signal.SIGKILL and written >= 30
    got = read_flight_log(path)
    assert got.truncated
    assert written - 20 <= len(got.ticks) <= written + 1
    for k, (inputs, outputs) in enumerate(got.ticks):
        assert inputs.t_s == k * 0.05
        assert first_difference(synthetic_tick(k)[1], outputs) is None
