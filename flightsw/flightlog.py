"""Flight logs: one MCAP file per vehicle and flight, holding everything ``step`` saw and did.

Every channel is JSON with a JSON schema (``jsonschema``), so Foxglove and PlotJuggler open
the file as it is. Channels (log time: the wall clock of the writer, ns; every message also
carries the mission time ``t_s`` and the tick number ``tick``):

- ``/flightsw/header``: the scenario (``msgspec.json.encode`` of
  :class:`~flightsw.core.config.Scenario`), its TOML text if known, the vehicle id, the
  software and log format versions. The same header is the file's ``flightsw`` metadata.
- ``/flightsw/step/inputs``: the :class:`~flightsw.core.agent.StepInputs` of each tick, every
  received message in arrival order with its wire type tag (``"type": "state"``, ...).
- ``/flightsw/step/outputs``: the :class:`~flightsw.core.agent.StepOutputs` of each tick but
  its diagnostics (setpoint, state message, plan request, plans).
- ``/flightsw/diagnostics``: the tick's :class:`~flightsw.core.agent.Diagnostics` (tracks,
  threat, phase, leader, d_rms ...), for plots.
- ``/flightsw/events``: free-form events (connection, arming, commands, faults): text + JSON.
- ``/flightsw/pose`` (``foxglove.PoseInFrame``) and ``/flightsw/scene``
  (``foxglove.SceneUpdate``): the vehicle, the peers it knows, its setpoint and the obstacles
  it tracks, in frame ``swarm`` with ENU axes (x east, y north, z up: Foxglove's 3D panel
  wants z up; the swarm frame itself is NED).

The structured channels are serialised generically from the dataclasses' and structs' type
hints, so a field added to ``StepInputs``, ``StepOutputs`` or ``Diagnostics`` is logged,
read back and compared by replay without a change here. numpy arrays become lists. Floats
round-trip exactly (shortest repr); JSON has no NaN or infinity, so those are written as the
strings ``"NaN"``, ``"Infinity"`` and ``"-Infinity"`` and read back as floats.

The writer closes a chunk and flushes the file at least every ``flush_interval_s`` (and at
every event), so a killed process leaves a file that :func:`read_flight_log` reads up to the
last flush; :meth:`FlightLogWriter.close` adds the summary and footer.
"""

from __future__ import annotations

import collections.abc
import contextlib
import dataclasses
import enum
import importlib.metadata
import math
import struct
import time
import types
import typing
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import msgspec
import numpy as np
import zstandard
from mcap.exceptions import McapError
from mcap.records import Channel, Message, Metadata
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from flightsw.core import messages as core_messages
from flightsw.core.agent import Diagnostics, StepInputs, StepOutputs
from flightsw.core.config import Scenario
from flightsw.errors import UsageError

LOG_FORMAT_VERSION = 1
"""Bumped when a reader of the previous version could not read the new files."""

HEADER_TOPIC = "/flightsw/header"
INPUTS_TOPIC = "/flightsw/step/inputs"
OUTPUTS_TOPIC = "/flightsw/step/outputs"
DIAGNOSTICS_TOPIC = "/flightsw/diagnostics"
EVENTS_TOPIC = "/flightsw/events"
POSE_TOPIC = "/flightsw/pose"
SCENE_TOPIC = "/flightsw/scene"
SCENE_FRAME = "swarm"
METADATA_NAME = "flightsw"


class FlightLogError(UsageError):
    """A file that is not a flight log this version can read."""


# ---------------------------------------------------------------------------------------------
# Generic JSON codec, driven by type hints


@dataclass(frozen=True)
class UnknownMessage:
    """A received object the log could not rebuild as a message type it knows (written as
    ``{"type": "opaque", ...}``): replay hands it to ``step`` like the original, which drops
    it as of unknown type."""

    class_name: str
    value: Any = None


_OPAQUE = "opaque"
_NONFINITE = {"NaN": math.nan, "Infinity": math.inf, "-Infinity": -math.inf}


def _enc_float(x: Any) -> Any:
    if type(x) is float:
        if x - x == 0.0:
            return x
        return "NaN" if x != x else ("Infinity" if x > 0.0 else "-Infinity")
    return _enc_any(x)


def _dec_float(v: Any) -> Any:
    return _NONFINITE[v] if type(v) is str else v


def _enc_array(a: np.ndarray) -> Any:
    if a.dtype.kind == "f" and not np.isfinite(a).all():
        return _enc_any(a.tolist())
    return a.tolist()


def _dec_array(v: Any) -> np.ndarray:
    a = np.array(v)
    if a.dtype.kind == "U":  # NaN or infinity among the numbers
        a = a.astype(float)
    return a


def _identity(x: Any) -> Any:
    return x


def _is_record(tp: Any) -> bool:
    return isinstance(tp, type) and (dataclasses.is_dataclass(tp) or issubclass(tp, msgspec.Struct))


def _struct_tag(cls: type) -> tuple[str, Any] | None:
    if not issubclass(cls, msgspec.Struct):
        return None
    config = cls.__struct_config__
    if config.tag is None or config.tag_field is None:  # msgspec sets both or neither
        return None
    return (config.tag_field, config.tag)


@dataclass(frozen=True)
class _RecordField:
    name: str
    """The attribute."""
    key: str
    """The JSON key (a struct's encode name)."""
    hint: Any
    init: bool


_RECORD_FIELDS: dict[type, tuple[_RecordField, ...]] = {}


def _record_fields(cls: type) -> tuple[_RecordField, ...]:
    fields = _RECORD_FIELDS.get(cls)
    if fields is None:
        hints = typing.get_type_hints(cls)
        if dataclasses.is_dataclass(cls):
            fields = tuple(
                _RecordField(f.name, f.name, hints[f.name], f.init) for f in dataclasses.fields(cls)
            )
        else:
            fields = tuple(
                _RecordField(f.name, f.encode_name, hints[f.name], True)
                for f in msgspec.structs.fields(cls)
            )
        _RECORD_FIELDS[cls] = fields
    return fields


def _optional_arg(tp: Any) -> Any | None:
    """``T`` for ``T | None``, else None."""
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) == 1 and len(typing.get_args(tp)) == 2:
            return args[0]
    return None


def _is_union(tp: Any) -> bool:
    return typing.get_origin(tp) in (typing.Union, types.UnionType)


_SEQUENCES = (tuple, list, collections.abc.Sequence)
_MAPPINGS = (dict, collections.abc.Mapping)
_ENCODERS: dict[Any, Callable[[Any], Any]] = {}
_DECODERS: dict[Any, Callable[[Any], Any]] = {}


def encoder(tp: Any) -> Callable[[Any], Any]:
    """A function from a value of type ``tp`` to plain JSON data (dicts, lists, str, int,
    float, bool, None)."""
    try:
        return _ENCODERS[tp]
    except (KeyError, TypeError):
        pass
    enc = _make_encoder(tp)
    with contextlib.suppress(TypeError):  # an unhashable hint is not cached
        _ENCODERS[tp] = enc
    return enc


def _make_encoder(tp: Any) -> Callable[[Any], Any]:
    if tp in (int, str, bool, type(None)):
        return _identity
    if tp is float:
        return _enc_float
    if tp is np.ndarray:
        return _enc_array
    inner = _optional_arg(tp)
    if inner is not None:
        enc_inner = encoder(inner)
        return lambda x: None if x is None else enc_inner(x)
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin is typing.Literal:
        return _identity
    if origin in _SEQUENCES and args:
        if origin is not tuple or (len(args) == 2 and args[1] is Ellipsis):
            item = encoder(args[0])
            return lambda x: [item(v) for v in x]
        encs = [encoder(a) for a in args]

        def fixed(x: Any) -> Any:
            if len(x) != len(encs):
                return _enc_any(x)
            return [e(v) for e, v in zip(encs, x, strict=True)]

        return fixed
    if origin in _MAPPINGS and len(args) == 2:
        enc_value = encoder(args[1])
        return lambda x: {_key(k): enc_value(v) for k, v in x.items()}
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        return lambda x: x.value
    if _is_record(tp):
        return _record_encoder(tp)
    return _enc_any


def _key(k: Any) -> str:
    return k.value if isinstance(k, enum.Enum) else str(k)


def _record_encoder(cls: type, exclude: frozenset[str] = frozenset()) -> Callable[[Any], Any]:
    fields = [f for f in _record_fields(cls) if f.name not in exclude]
    pairs: list[tuple[str, str, Callable[[Any], Any]]] = []

    def encode(x: Any) -> dict[str, Any]:
        if not pairs:  # resolved on first use: records may refer to each other
            pairs.extend((f.name, f.key, encoder(f.hint)) for f in fields)
        out = {} if tag is None else {tag[0]: tag[1]}
        for name, key, enc in pairs:
            out[key] = enc(getattr(x, name))
        return out

    tag = _struct_tag(cls)
    return encode


def _enc_any(x: Any) -> Any:
    """Encode by the value's own type (for fields typed ``object``/``Any``)."""
    if x is None or (isinstance(x, bool | int | str) and not isinstance(x, enum.Enum)):
        return x
    if isinstance(x, float):
        return _enc_float(float(x))
    if isinstance(x, enum.Enum):
        return x.value
    if isinstance(x, np.ndarray):
        return _enc_array(x)
    if isinstance(x, np.generic):
        return _enc_any(x.item())
    cls = type(x)
    if _is_record(cls):
        value = encoder(cls)(x)
        if _struct_tag(cls) is not None:
            return value
        return {"type": _OPAQUE, "class": _class_name(cls), "value": value}
    if isinstance(x, Mapping):
        return {_key(k): _enc_any(v) for k, v in x.items()}
    if isinstance(x, list | tuple | set | frozenset):
        return [_enc_any(v) for v in x]
    return {"type": _OPAQUE, "class": _class_name(cls), "value": repr(x)}


def _class_name(cls: type) -> str:
    return f"{cls.__module__}.{cls.__qualname__}"


def _tagged_structs() -> dict[Any, type]:
    """Tag -> struct type of every message the log rebuilds by its tag."""
    from flightsw import wire

    found: dict[Any, type] = {}
    for module in (core_messages, wire):
        for obj in vars(module).values():
            if isinstance(obj, type) and issubclass(obj, msgspec.Struct):
                tag = _struct_tag(obj)
                if tag is not None:
                    found.setdefault(tag[1], obj)
    return found


_TAGGED: dict[Any, type] = {}


def decoder(tp: Any) -> Callable[[Any], Any]:
    """The inverse of :func:`encoder`: plain JSON data back to a value of type ``tp``."""
    try:
        return _DECODERS[tp]
    except (KeyError, TypeError):
        pass
    dec = _make_decoder(tp)
    with contextlib.suppress(TypeError):
        _DECODERS[tp] = dec
    return dec


def _make_decoder(tp: Any) -> Callable[[Any], Any]:
    if tp in (int, str, bool, type(None)):
        return _identity
    if tp is float:
        return _dec_float
    if tp is np.ndarray:
        return _dec_array
    inner = _optional_arg(tp)
    if inner is not None:
        dec_inner = decoder(inner)
        return lambda v: None if v is None else dec_inner(v)
    if _is_union(tp):
        return _dec_any
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin is typing.Literal:
        return _identity
    if origin in _SEQUENCES and args:
        make = list if origin is list else tuple
        if origin is not tuple or (len(args) == 2 and args[1] is Ellipsis):
            item = decoder(args[0])
            return lambda v: make(item(x) for x in v)
        decs = [decoder(a) for a in args]

        def fixed(v: Any) -> Any:
            if len(v) != len(decs):
                return tuple(_dec_any(x) for x in v)
            return tuple(d(x) for d, x in zip(decs, v, strict=True))

        return fixed
    if origin in _MAPPINGS and len(args) == 2:
        dec_key, dec_value = _key_decoder(args[0]), decoder(args[1])
        return lambda v: {dec_key(k): dec_value(x) for k, x in v.items()}
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        return tp
    if _is_record(tp):
        return _record_decoder(tp)
    return _dec_any


def _key_decoder(tp: Any) -> Callable[[str], Any]:
    if tp is int:
        return int
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        return tp
    return _identity


def _record_decoder(cls: type, exclude: frozenset[str] = frozenset()) -> Callable[..., Any]:
    fields = [f for f in _record_fields(cls) if f.init and f.name not in exclude]
    triples: list[tuple[str, str, Callable[[Any], Any]]] = []

    def decode(v: Mapping[str, Any], **given: Any) -> Any:
        if not triples:
            triples.extend((f.name, f.key, decoder(f.hint)) for f in fields)
        # A field missing from an older log takes its default.
        kwargs = {name: dec(v[key]) for name, key, dec in triples if key in v}
        return cls(**kwargs, **given)

    return decode


def _dec_any(v: Any) -> Any:
    """Decode by what the data says (for fields typed ``object``/``Any``)."""
    if isinstance(v, dict):
        kind = v.get("type")
        if not _TAGGED:
            _TAGGED.update(_tagged_structs())
        if isinstance(kind, str | int) and kind in _TAGGED:
            try:
                return decoder(_TAGGED[kind])(v)
            except (TypeError, KeyError, ValueError, IndexError):  # not what the tag says
                return UnknownMessage(f"tagged {kind!r}", v)
        if kind == _OPAQUE and "class" in v:
            return UnknownMessage(str(v["class"]), v.get("value"))
        return {k: _dec_any(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_dec_any(x) for x in v]
    return v


# ---------------------------------------------------------------------------------------------
# JSON schemas (inlined, one type per field: what Foxglove's schema parser reads)

_FLOAT_NOTE = "NaN and ±inf are written as the strings NaN, Infinity, -Infinity"


def json_schema(tp: Any, title: str | None = None) -> dict[str, Any]:
    """The JSON schema of :func:`encoder`'s output for ``tp``."""
    schema = _schema(tp, ())
    if title is not None:
        schema = {"title": title, **schema}
    return schema


def _schema(tp: Any, seen: tuple[type, ...]) -> dict[str, Any]:
    if tp is bool:
        return {"type": "boolean"}
    if tp is int:
        return {"type": "integer"}
    if tp is str:
        return {"type": "string"}
    if tp is float:
        return {"type": "number", "description": _FLOAT_NOTE}
    if tp is np.ndarray:
        return {"type": "array", "items": {"type": "number"}}
    inner = _optional_arg(tp)
    if inner is not None:
        schema = dict(_schema(inner, seen))
        schema["description"] = f"{schema.get('description', '')} (null: none)".strip()
        return schema
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin is typing.Literal:
        return {"type": _json_type(args[0]), "enum": list(args)}
    if origin in _SEQUENCES and args:
        return {"type": "array", "items": _schema(args[0], seen)}
    if origin in _MAPPINGS and len(args) == 2:
        return {"type": "object", "additionalProperties": _schema(args[1], seen)}
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        return {"type": "string", "enum": [m.value for m in tp]}
    if _is_record(tp) and tp not in seen:
        return _record_schema(tp, (*seen, tp))
    return {"type": "object", "description": "any value; a message carries its `type` tag"}


def _json_type(value: Any) -> str:
    if isinstance(value, bool):
        return "boolean"
    return "integer" if isinstance(value, int) else "string"


def _record_schema(
    cls: type, seen: tuple[type, ...], exclude: frozenset[str] = frozenset()
) -> dict[str, Any]:
    props: dict[str, Any] = {}
    tag = _struct_tag(cls)
    if tag is not None:
        props[tag[0]] = {"type": _json_type(tag[1]), "const": tag[1]}
    for f in _record_fields(cls):
        if f.name not in exclude:
            props[f.key] = _schema(f.hint, seen)
    schema: dict[str, Any] = {"type": "object", "properties": props, "required": list(props)}
    doc = (cls.__doc__ or "").strip().split("\n\n")[0]
    if doc and not doc.startswith(f"{cls.__name__}("):
        schema["description"] = " ".join(doc.split())
    return schema


def _tick_schema(cls: type, title: str, exclude: frozenset[str] = frozenset()) -> dict[str, Any]:
    base = _record_schema(cls, (cls,), exclude)
    props = {
        "tick": {"type": "integer", "description": "tick number, from 0"},
        "t_s": {"type": "number", "description": "mission time, s"},
        **base["properties"],
    }
    return {"title": title, **base, "properties": props, "required": list(props)}


# ---------------------------------------------------------------------------------------------
# Foxglove schemas (the subset of foxglove.PoseInFrame / foxglove.SceneUpdate written here)


def _fox_object(title: str, props: dict[str, Any]) -> dict[str, Any]:
    return {"title": title, "type": "object", "properties": props, "required": list(props)}


def _fox_numbers(title: str, names: str) -> dict[str, Any]:
    return _fox_object(title, {n: {"type": "number"} for n in names})


def _fox_unused(title: str) -> dict[str, Any]:
    """A primitive list the scene never fills (always written, empty: Foxglove requires it)."""
    return {"type": "array", "maxItems": 0, "items": {"title": title, "type": "object"}}


_FOX_TIME = {
    "type": "object",
    "title": "time",
    "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
    },
}
_FOX_DURATION = {
    "type": "object",
    "title": "duration",
    "properties": {
        "sec": {"type": "integer"},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
    },
}
_FOX_VECTOR3 = _fox_numbers("foxglove.Vector3", "xyz")
_FOX_POSE = _fox_object(
    "foxglove.Pose",
    {"position": _FOX_VECTOR3, "orientation": _fox_numbers("foxglove.Quaternion", "xyzw")},
)
_FOX_COLOR = _fox_numbers("foxglove.Color", "rgba")
_FOX_SPHERE = _fox_object(
    "foxglove.SpherePrimitive", {"pose": _FOX_POSE, "size": _FOX_VECTOR3, "color": _FOX_COLOR}
)
_FOX_CYLINDER = _fox_object(
    "foxglove.CylinderPrimitive",
    {
        "pose": _FOX_POSE,
        "size": _FOX_VECTOR3,
        "bottom_scale": {"type": "number"},
        "top_scale": {"type": "number"},
        "color": _FOX_COLOR,
    },
)
_FOX_TEXT = _fox_object(
    "foxglove.TextPrimitive",
    {
        "pose": _FOX_POSE,
        "billboard": {"type": "boolean"},
        "font_size": {"type": "number"},
        "scale_invariant": {"type": "boolean"},
        "color": _FOX_COLOR,
        "text": {"type": "string"},
    },
)
_FOX_KEY_VALUE = _fox_object(
    "foxglove.KeyValuePair", {"key": {"type": "string"}, "value": {"type": "string"}}
)
POSE_IN_FRAME_SCHEMA: dict[str, Any] = _fox_object(
    "foxglove.PoseInFrame",
    {"timestamp": _FOX_TIME, "frame_id": {"type": "string"}, "pose": _FOX_POSE},
)
SCENE_UPDATE_SCHEMA: dict[str, Any] = _fox_object(
    "foxglove.SceneUpdate",
    {
        "deletions": {
            "type": "array",
            "items": _fox_object(
                "foxglove.SceneEntityDeletion",
                {
                    "timestamp": _FOX_TIME,
                    "type": {
                        "title": "foxglove.SceneEntityDeletionType",
                        "oneOf": [
                            {"title": "MATCHING_ID", "const": 0},
                            {"title": "ALL", "const": 1},
                        ],
                    },
                    "id": {"type": "string"},
                },
            ),
        },
        "entities": {
            "type": "array",
            "items": _fox_object(
                "foxglove.SceneEntity",
                {
                    "timestamp": _FOX_TIME,
                    "frame_id": {"type": "string"},
                    "id": {"type": "string"},
                    "lifetime": _FOX_DURATION,
                    "frame_locked": {"type": "boolean"},
                    "metadata": {"type": "array", "items": _FOX_KEY_VALUE},
                    "arrows": _fox_unused("foxglove.ArrowPrimitive"),
                    "cubes": _fox_unused("foxglove.CubePrimitive"),
                    "spheres": {"type": "array", "items": _FOX_SPHERE},
                    "cylinders": {"type": "array", "items": _FOX_CYLINDER},
                    "lines": _fox_unused("foxglove.LinePrimitive"),
                    "triangles": _fox_unused("foxglove.TriangleListPrimitive"),
                    "texts": {"type": "array", "items": _FOX_TEXT},
                    "models": _fox_unused("foxglove.ModelPrimitive"),
                },
            ),
        },
    },
)

_EVENT_SCHEMA: dict[str, Any] = _fox_object(
    "flightsw.Event",
    {
        "t_s": {"type": "number", "description": "mission time of the last tick (null: none)"},
        "kind": {"type": "string", "description": "connection, arming, command, fault, ..."},
        "text": {"type": "string"},
        "fields": {"type": "object", "description": "free-form JSON"},
    },
)
_HEADER_SCHEMA: dict[str, Any] = _fox_object(
    "flightsw.LogHeader",
    {
        "log_format_version": {"type": "integer"},
        "software_version": {"type": "string"},
        "vehicle_id": {"type": "integer"},
        "scenario": {"type": "object", "description": "flightsw.core.config.Scenario"},
        "scenario_toml": {"type": "string", "description": "the scenario file (null: unknown)"},
        "started_unix_ns": {"type": "integer"},
    },
)

_COLOR_OWN = {"r": 0.1, "g": 0.45, "b": 0.95, "a": 1.0}
_COLOR_PEER = {"r": 0.95, "g": 0.6, "b": 0.1, "a": 1.0}
_COLOR_SETPOINT = {"r": 0.2, "g": 0.85, "b": 0.3, "a": 0.8}
_COLOR_OBSTACLE = {"r": 0.55, "g": 0.55, "b": 0.6, "a": 0.9}
_COLOR_DANGER = {"r": 0.95, "g": 0.15, "b": 0.1, "a": 0.25}
_COLOR_TEXT = {"r": 1.0, "g": 1.0, "b": 1.0, "a": 1.0}
_DRONE_DIAMETER_M = 1.0
_IDENTITY_Q = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}


def _stamp(ns: int) -> dict[str, int]:
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _enu(n: float, e: float, d: float) -> dict[str, float]:
    return {"x": float(e), "y": float(n), "z": float(-d)}


def _yaw_q(yaw_ned_rad: float) -> dict[str, float]:
    """A rotation about ENU z by the heading (NED yaw is clockwise from north)."""
    half = 0.5 * (0.5 * math.pi - yaw_ned_rad)
    return {"x": 0.0, "y": 0.0, "z": math.sin(half), "w": math.cos(half)}


def _finite(*xs: float) -> bool:
    return all(math.isfinite(x) for x in xs)


# ---------------------------------------------------------------------------------------------
# Writer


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


def _entity(ts: dict[str, int], eid: str, **primitives: list[dict[str, Any]]) -> dict[str, Any]:
    """A ``foxglove.SceneEntity``; every primitive list present (empty if unused)."""
    out = {
        "timestamp": ts,
        "frame_id": SCENE_FRAME,
        "id": eid,
        "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": False,
        "metadata": [],
    }
    for kind in (
        "arrows",
        "cubes",
        "spheres",
        "cylinders",
        "lines",
        "triangles",
        "texts",
        "models",
    ):
        out[kind] = primitives.get(kind, [])
    return out


def _at(position: dict[str, float]) -> dict[str, Any]:
    return {"position": position, "orientation": _IDENTITY_Q}


def _sphere(position: dict[str, float], diameter_m: float, color: dict[str, float]):
    size = {"x": diameter_m, "y": diameter_m, "z": diameter_m}
    return {"pose": _at(position), "size": size, "color": color}


def _cylinder(position: dict[str, float], diameter_m: float, height_m: float, color):
    size = {"x": diameter_m, "y": diameter_m, "z": height_m}
    return {
        "pose": _at(position),
        "size": size,
        "bottom_scale": 1.0,
        "top_scale": 1.0,
        "color": color,
    }


def _drone(ts: dict[str, int], eid: str, label: str, position: dict[str, float], color):
    """A drone: a sphere with its name above it."""
    above = {**position, "z": position["z"] + _DRONE_DIAMETER_M}
    text = {
        "pose": _at(above),
        "billboard": True,
        "font_size": 14.0,
        "scale_invariant": True,
        "color": _COLOR_TEXT,
        "text": label,
    }
    return _entity(ts, eid, spheres=[_sphere(position, _DRONE_DIAMETER_M, color)], texts=[text])


# ---------------------------------------------------------------------------------------------
# Reader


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
