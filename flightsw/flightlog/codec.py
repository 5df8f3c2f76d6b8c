"""The typed JSON codec of the flight log, driven by type hints, and the JSON schemas of its
channels (inlined, one type per field: what Foxglove's schema parser reads)."""

from __future__ import annotations

import collections.abc
import contextlib
import dataclasses
import enum
import math
import types
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import msgspec
import numpy as np

from flightsw.core import messages as core_messages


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
