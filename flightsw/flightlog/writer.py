"""Writes one vehicle's flight log (MCAP, JSON channels), flushed so that a killed process
leaves a readable file."""

from __future__ import annotations

import importlib.metadata
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import msgspec
from mcap.writer import CompressionType, Writer

from flightsw.core import messages as core_messages
from flightsw.core.agent import Diagnostics, StepInputs, StepOutputs
from flightsw.core.config import Scenario
from flightsw.flightlog.codec import (
    _enc_any,
    _enc_float,
    _record_encoder,
    _tick_schema,
)
from flightsw.flightlog.foxglove import (
    _COLOR_DANGER,
    _COLOR_OBSTACLE,
    _COLOR_OWN,
    _COLOR_PEER,
    _COLOR_SETPOINT,
    _EVENT_SCHEMA,
    _HEADER_SCHEMA,
    _IDENTITY_Q,
    POSE_IN_FRAME_SCHEMA,
    SCENE_UPDATE_SCHEMA,
    _cylinder,
    _drone,
    _entity,
    _enu,
    _finite,
    _sphere,
    _stamp,
    _yaw_q,
)
from flightsw.flightlog.topics import (
    DIAGNOSTICS_TOPIC,
    EVENTS_TOPIC,
    HEADER_TOPIC,
    INPUTS_TOPIC,
    LOG_FORMAT_VERSION,
    METADATA_NAME,
    OUTPUTS_TOPIC,
    POSE_TOPIC,
    SCENE_FRAME,
    SCENE_TOPIC,
)


@dataclass
class ManualClock:
    """A clock that shows what it is set to (ns): simulated or replayed log time."""

    ns: int = 0

    def __call__(self) -> int:
        return self.ns


def software_version() -> str:
    try:
        return importlib.metadata.version("flightsw")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


class FlightLogWriter:
    """Writes one vehicle's flight to ``path`` (MCAP, JSON channels; see the module doc).

    Call :meth:`tick` once per control tick with what ``step`` got and gave, :meth:`event`
    for anything else worth knowing, and :meth:`close` at the end (or use it as a context
    manager). Not thread-safe: call it from one thread (the control loop).

    ``clock_ns`` gives the log time (wall clock, ns since the Unix epoch; a
    :class:`ManualClock` for simulated or replayed flights) and paces the flushes: at least
    every ``flush_interval_s`` of log time the chunk in progress goes to the file.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        scenario: Scenario,
        vehicle_id: int,
        scenario_toml: str | None = None,
        clock_ns: Callable[[], int] = time.time_ns,
        flush_interval_s: float = 0.5,
        chunk_size: int = 1 << 20,
    ) -> None:
        self.path = Path(path)
        self.vehicle_id = vehicle_id
        self._clock_ns = clock_ns
        self._flush_interval_ns = round(flush_interval_s * 1e9)
        self._altitude_m = scenario.mission.altitude_m
        self._ticks = 0
        self._last_t_s: float | None = None
        self._peers: dict[int, tuple[float, float, float]] = {}
        self._closed = False
        self._encode_inputs = _record_encoder(StepInputs)
        self._encode_outputs = _record_encoder(StepOutputs, frozenset({"diagnostics"}))
        self._encode_diagnostics = _record_encoder(Diagnostics)
        self._json = msgspec.json.Encoder()

        self._file: IO[bytes] = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        self._mcap = Writer(self._file, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._mcap.start(profile="", library=f"flightsw/{software_version()}")
        self._channels = {
            HEADER_TOPIC: self._channel(HEADER_TOPIC, _HEADER_SCHEMA),
            INPUTS_TOPIC: self._channel(
                INPUTS_TOPIC, _tick_schema(StepInputs, "flightsw.StepInputs")
            ),
            OUTPUTS_TOPIC: self._channel(
                OUTPUTS_TOPIC,
                _tick_schema(StepOutputs, "flightsw.StepOutputs", frozenset({"diagnostics"})),
            ),
            DIAGNOSTICS_TOPIC: self._channel(
                DIAGNOSTICS_TOPIC, _tick_schema(Diagnostics, "flightsw.Diagnostics")
            ),
            EVENTS_TOPIC: self._channel(EVENTS_TOPIC, _EVENT_SCHEMA),
            POSE_TOPIC: self._channel(POSE_TOPIC, POSE_IN_FRAME_SCHEMA),
            SCENE_TOPIC: self._channel(SCENE_TOPIC, SCENE_UPDATE_SCHEMA),
        }
        now = clock_ns()
        scenario_json = msgspec.json.encode(scenario)
        header = {
            "log_format_version": LOG_FORMAT_VERSION,
            "software_version": software_version(),
            "vehicle_id": vehicle_id,
            "scenario": msgspec.Raw(scenario_json),
            "scenario_toml": scenario_toml,
            "started_unix_ns": now,
        }
        self._mcap.add_metadata(
            METADATA_NAME,
            {
                "log_format_version": str(LOG_FORMAT_VERSION),
                "software_version": software_version(),
                "vehicle_id": str(vehicle_id),
                "scenario_json": scenario_json.decode(),
                "scenario_toml": scenario_toml or "",
                "started_unix_ns": str(now),
            },
        )
        self._write(HEADER_TOPIC, now, header)
        self._mcap.flush()
        self._last_flush_ns = now

    def _channel(self, topic: str, schema: dict[str, Any]) -> int:
        schema_id = self._mcap.register_schema(
            name=schema["title"], encoding="jsonschema", data=msgspec.json.encode(schema)
        )
        return self._mcap.register_channel(topic, message_encoding="json", schema_id=schema_id)

    def _write(self, topic: str, log_ns: int, payload: Any, sequence: int = 0) -> None:
        self._mcap.add_message(
            channel_id=self._channels[topic],
            log_time=log_ns,
            publish_time=log_ns,
            data=self._json.encode(payload),
            sequence=sequence,
        )

    @property
    def ticks_written(self) -> int:
        return self._ticks

    def tick(self, inputs: StepInputs, outputs: StepOutputs) -> None:
        """Log one control tick: the inputs given to ``step`` and the outputs it returned."""
        if self._closed:
            raise ValueError("flight log is closed")
        log_ns = self._clock_ns()
        k = self._ticks
        t = inputs.t_s
        stamp = {"tick": k, "t_s": _enc_float(t)}
        self._write(INPUTS_TOPIC, log_ns, {"tick": k, **self._encode_inputs(inputs)}, k)
        self._write(OUTPUTS_TOPIC, log_ns, {**stamp, **self._encode_outputs(outputs)}, k)
        self._write(
            DIAGNOSTICS_TOPIC, log_ns, {**stamp, **self._encode_diagnostics(outputs.diagnostics)}, k
        )
        self._note_peers(inputs)
        self._write_pose_and_scene(inputs, outputs, log_ns, k)
        self._ticks = k + 1
        self._last_t_s = t
        # Also when the clock went back (it was set to another time base).
        if not 0 <= log_ns - self._last_flush_ns < self._flush_interval_ns:
            self.flush()

    def event(self, kind: str, text: str, **fields: Any) -> None:
        """Log a free-form event (connection, arming, command, fault, ...) and flush."""
        if self._closed:
            raise ValueError("flight log is closed")
        now = self._clock_ns()
        payload = {
            "t_s": None if self._last_t_s is None else _enc_float(self._last_t_s),
            "kind": kind,
            "text": text,
            "fields": _enc_any(fields),
        }
        self._write(EVENTS_TOPIC, now, payload)
        self.flush()

    def flush(self) -> None:
        """Close the chunk in progress and push it to the file (not fsync: it survives the
        process, not a power cut)."""
        self._mcap.flush()
        self._last_flush_ns = self._clock_ns()

    def close(self) -> None:
        """Write the summary and footer and close the file. Idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            self._mcap.finish()
        finally:
            self._file.close()

    def __enter__(self) -> FlightLogWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _note_peers(self, inputs: StepInputs) -> None:
        for msg in inputs.messages:
            if isinstance(msg, core_messages.StateMsg) and msg.sender_id != self.vehicle_id:
                pos = msg.pos_ned_m
                if len(pos) == 3 and _finite(*pos):
                    self._peers[msg.sender_id] = pos

    def _write_pose_and_scene(
        self, inputs: StepInputs, outputs: StepOutputs, log_ns: int, k: int
    ) -> None:
        ts = _stamp(log_ns)
        n, e, d = (float(x) for x in inputs.own.pos_ned_m[:3])
        own_known = _finite(n, e, d)
        if own_known:
            yaw = float(outputs.setpoint.yaw_rad)
            pose = {
                "position": _enu(n, e, d),
                "orientation": _yaw_q(yaw) if math.isfinite(yaw) else _IDENTITY_Q,
            }
            self._write(
                POSE_TOPIC, log_ns, {"timestamp": ts, "frame_id": SCENE_FRAME, "pose": pose}, k
            )
        diag = outputs.diagnostics
        entities = []
        if own_known:
            lead = " (leader)" if diag.leader_id == self.vehicle_id else ""
            entities.append(
                _drone(ts, "own", f"UAV{self.vehicle_id}{lead}", _enu(n, e, d), _COLOR_OWN)
            )
        for pid, (pn, pe, pd) in sorted(self._peers.items()):
            label = f"UAV{pid}" + (" (leader)" if diag.leader_id == pid else "")
            entities.append(_drone(ts, f"peer/{pid}", label, _enu(pn, pe, pd), _COLOR_PEER))
        sp = [float(x) for x in outputs.setpoint.pos_ned_m[:3]]
        if len(sp) == 3 and _finite(*sp):
            entities.append(
                _entity(ts, "setpoint", spheres=[_sphere(_enu(*sp), 0.4, _COLOR_SETPOINT)])
            )
        alt = self._altitude_m
        for tr in diag.tracks:
            (tn, te), r = tr.pos_ne_m, tr.radius_m
            if _finite(tn, te, r):
                tall = _cylinder(_enu(tn, te, -alt), 2.0 * r, 2.0 * alt, _COLOR_OBSTACLE)
                entities.append(_entity(ts, f"track/{tr.track_id}", cylinders=[tall]))
        threat = diag.threat
        if threat is not None and threat.raised:
            (pn, pe), rr = threat.point_of_impact_ne_m, threat.danger_radius_m
            if _finite(pn, pe, rr):
                disc = _cylinder(_enu(pn, pe, -alt), 2.0 * rr, 0.2, _COLOR_DANGER)
                entities.append(_entity(ts, "danger_zone", cylinders=[disc]))
        scene = {"deletions": [{"timestamp": ts, "type": 1, "id": ""}], "entities": entities}
        self._write(SCENE_TOPIC, log_ns, scene, k)
