"""Reads a flight log back, closed or torn: the whole of it, or a few channels."""

from __future__ import annotations

import struct
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgspec
import zstandard
from mcap.exceptions import McapError
from mcap.records import Channel, Message, Metadata
from mcap.stream_reader import StreamReader

from flightsw.core.agent import Diagnostics, StepInputs, StepOutputs
from flightsw.core.config import Scenario
from flightsw.flightlog.codec import (
    _dec_any,
    _dec_float,
    _record_decoder,
)
from flightsw.flightlog.topics import (
    DIAGNOSTICS_TOPIC,
    EVENTS_TOPIC,
    HEADER_TOPIC,
    INPUTS_TOPIC,
    LOG_FORMAT_VERSION,
    METADATA_NAME,
    OUTPUTS_TOPIC,
    FlightLogError,
)


@dataclass(frozen=True)
class LogHeader:
    scenario: Scenario
    vehicle_id: int
    software_version: str
    log_format_version: int
    scenario_toml: str | None = None
    started_unix_ns: int = 0


@dataclass(frozen=True)
class LogEvent:
    log_time_ns: int
    t_s: float | None
    kind: str
    text: str
    fields: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class FlightLog:
    """One vehicle's flight as logged: ``ticks[k]`` is what ``step`` got and gave at tick k."""

    header: LogHeader
    ticks: list[tuple[StepInputs, StepOutputs]]
    tick_log_time_ns: list[int]
    """Log time (wall clock, ns) of each tick."""
    events: list[LogEvent]
    truncated: bool
    """The file has no footer (the writer did not close it): what is here is everything up
    to the last complete record."""

    @property
    def diagnostics(self) -> list[Diagnostics]:
        return [out.diagnostics for _, out in self.ticks]

    @property
    def duration_s(self) -> float:
        if not self.ticks:
            return 0.0
        return self.ticks[-1][0].t_s - self.ticks[0][0].t_s


_TRUNCATION_ERRORS = (McapError, ValueError, struct.error, EOFError, zstandard.ZstdError)
"""What a torn last record raises inside the MCAP stream reader (CRC mismatch, short read,
incomplete zstd frame)."""


def read_flight_log(path: str | Path) -> FlightLog:
    """Read a flight log, closed or not; raise :class:`FlightLogError` if it is not one."""
    path = Path(path)
    scan = _scan(path, None)
    header = _read_header(path, scan.messages.get(HEADER_TOPIC, []), scan.metadata)
    ticks, times = _read_ticks(path, scan.messages)
    events = [_read_event(ns, data) for ns, data in scan.messages.get(EVENTS_TOPIC, [])]
    return FlightLog(header, ticks, times, events, scan.truncated)


@dataclass(frozen=True)
class Channels:
    """Some channels of a flight log, undecoded beyond JSON."""

    messages: dict[str, list[tuple[int, Any]]]
    """Per topic asked for, ``(log_time_ns, message)`` in log order ([] if none)."""
    truncated: bool
    """The file has no footer: the messages end at the last complete record."""


def read_channels(path: str | Path, topics: Iterable[str]) -> Channels:
    """The messages of ``topics`` (e.g. :data:`DIAGNOSTICS_TOPIC`) of a flight log, closed or
    torn, without decoding the others: quicker than :func:`read_flight_log` when a figure
    needs one series. Raises :class:`FlightLogError` if it is not a flight log."""
    path = Path(path)
    wanted = frozenset(topics)
    scan = _scan(path, wanted)
    if HEADER_TOPIC not in scan.topics_seen and scan.metadata is None:
        raise FlightLogError(f"{path}: no flightsw header in this file")
    return Channels(
        {t: [(ns, msgspec.json.decode(data)) for ns, data in scan.messages.get(t, [])]
         for t in wanted},
        scan.truncated,
    )  # fmt: skip


@dataclass(frozen=True)
class _Scan:
    messages: dict[str, list[tuple[int, bytes]]]
    metadata: dict[str, str] | None
    topics_seen: frozenset[str]
    truncated: bool


def _scan(path: Path, topics: frozenset[str] | None) -> _Scan:
    """The raw messages of ``topics`` (None: all) and the flightsw metadata record, reading
    up to the end or to a torn last record."""
    ids: dict[int, str] = {}
    by_topic: dict[str, list[tuple[int, bytes]]] = {}
    metadata: dict[str, str] | None = None
    truncated = True
    try:
        f = open(path, "rb")  # noqa: SIM115 - closed below
    except OSError as exc:
        raise FlightLogError(f"{path}: cannot read flight log: {exc.strerror}") from None
    with f:
        reader = StreamReader(f, validate_crcs=True)
        try:
            for record in reader.records:
                if isinstance(record, Message):
                    topic = ids.get(record.channel_id)
                    if topic is not None and (topics is None or topic in topics):
                        by_topic.setdefault(topic, []).append((record.log_time, record.data))
                elif isinstance(record, Channel):
                    ids[record.id] = record.topic
                elif isinstance(record, Metadata) and record.name == METADATA_NAME:
                    metadata = dict(record.metadata)
            truncated = False  # the records ended at the footer and the closing magic
        except _TRUNCATION_ERRORS as exc:
            if not ids and metadata is None:
                raise FlightLogError(f"{path}: not a flight log ({exc})") from None
    return _Scan(by_topic, metadata, frozenset(ids.values()), truncated)


def _read_header(
    path: Path, messages: list[tuple[int, bytes]], metadata: dict[str, str] | None
) -> LogHeader:
    if messages:
        raw = msgspec.json.decode(messages[0][1])
        scenario_raw = raw["scenario"]
        fields = raw
    elif metadata is not None:
        scenario_raw = msgspec.json.decode(metadata["scenario_json"])
        fields = {
            **metadata,
            "vehicle_id": int(metadata["vehicle_id"]),
            "log_format_version": int(metadata["log_format_version"]),
            "started_unix_ns": int(metadata.get("started_unix_ns", 0)),
            "scenario_toml": metadata.get("scenario_toml") or None,
        }
    else:
        raise FlightLogError(f"{path}: no flightsw header in this file")
    version = int(fields["log_format_version"])
    if version > LOG_FORMAT_VERSION:
        raise FlightLogError(
            f"{path}: log format {version} is newer than this reader's ({LOG_FORMAT_VERSION})"
        )
    try:
        scenario = msgspec.convert(scenario_raw, Scenario)
    except msgspec.ValidationError as exc:
        raise FlightLogError(f"{path}: the logged scenario does not load: {exc}") from None
    return LogHeader(
        scenario=scenario,
        vehicle_id=int(fields["vehicle_id"]),
        software_version=str(fields["software_version"]),
        log_format_version=version,
        scenario_toml=fields.get("scenario_toml"),
        started_unix_ns=int(fields.get("started_unix_ns", 0)),
    )


def _read_ticks(
    path: Path, by_topic: dict[str, list[tuple[int, bytes]]]
) -> tuple[list[tuple[StepInputs, StepOutputs]], list[int]]:
    """Pair each tick's inputs, outputs and diagnostics; a tick missing one (the last, torn
    one) is left out."""
    decode_inputs = _record_decoder(StepInputs)
    decode_outputs = _record_decoder(StepOutputs, frozenset({"diagnostics"}))
    decode_diagnostics = _record_decoder(Diagnostics)

    def by_tick(topic: str) -> dict[int, tuple[int, dict[str, Any]]]:
        out = {}
        for ns, data in by_topic.get(topic, []):
            raw = msgspec.json.decode(data)
            out[raw["tick"]] = (ns, raw)
        return out

    inputs, outputs, diags = (
        by_tick(INPUTS_TOPIC),
        by_tick(OUTPUTS_TOPIC),
        by_tick(DIAGNOSTICS_TOPIC),
    )
    ticks, times = [], []
    for k in sorted(inputs):
        if k not in outputs or k not in diags:
            continue
        ns, raw_in = inputs[k]
        try:
            diagnostics = decode_diagnostics(diags[k][1])
            tick = (decode_inputs(raw_in), decode_outputs(outputs[k][1], diagnostics=diagnostics))
        except (TypeError, KeyError, ValueError) as exc:
            raise FlightLogError(
                f"{path}: tick {k} does not fit this version's step types: {exc}"
            ) from None
        ticks.append(tick)
        times.append(ns)
    return ticks, times


def _read_event(ns: int, data: bytes) -> LogEvent:
    raw = msgspec.json.decode(data)
    t = raw.get("t_s")
    return LogEvent(
        log_time_ns=ns,
        t_s=None if t is None else _dec_float(t),
        kind=str(raw.get("kind", "")),
        text=str(raw.get("text", "")),
        fields=_dec_any(raw.get("fields") or {}),
    )
