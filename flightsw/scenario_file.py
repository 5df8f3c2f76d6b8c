"""Load a scenario TOML file into a validated :class:`~flightsw.core.config.Scenario`.

Every mistake becomes one :class:`~flightsw.errors.ConfigError` line of the form
``FILE: KEY: what is wrong (what is allowed)``.
"""

from __future__ import annotations

import copy
import json
import re
import tomllib
import typing
from pathlib import Path
from typing import Any, TypeVar

import msgspec

from flightsw.core.config import Scenario, conditions_preset
from flightsw.errors import ConfigError

T = TypeVar("T")

_PATH_RE = re.compile(r"^(?P<msg>.*?)(?: - at `\$(?P<path>[^`]*)`)?$", re.S)
_KEY_IN_MSG_RE = re.compile(r"^`(?P<key>[\w.\[\]]+)` (?P<msg>.*)$", re.S)
_FIELD_RE = re.compile(r"(?:unknown|missing required) field `(?P<field>[^`]+)`")


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate ``path``; raise :class:`ConfigError` naming file and key."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read scenario file: {exc.strerror}") from None
    if path.suffix == ".json":
        try:
            raw = json.loads(text)
        except ValueError as exc:
            raise ConfigError(f"{path}: not valid JSON: {exc}") from None
        if not isinstance(raw, dict):
            raise ConfigError(f"{path}: (top level): expected an object")
        return _convert(raw, str(path), path.stem)
    return parse_scenario(text, source=str(path), default_name=path.stem)


def write_scenario_json(scenario: Scenario, path: Path) -> None:
    """Write ``scenario`` (overrides applied) so that :func:`load_scenario` reads it back
    equal: every process of a run flies the same file."""
    path.write_bytes(msgspec.json.format(msgspec.json.encode(scenario)))


def parse_scenario(text: str, source: str = "<string>", default_name: str = "") -> Scenario:
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: not valid TOML: {exc}") from None
    return _convert(raw, source, default_name)


def _convert(raw: dict[str, Any], source: str, default_name: str) -> Scenario:
    raw.setdefault("name", default_name)
    return scenario_from_mapping(raw, source)


def scenario_from_mapping(raw: dict[str, Any], source: str = "<mapping>") -> Scenario:
    """Validate a scenario given as the TOML file's table (``lambda``, not ``lambda_``).
    A ``sim.conditions`` preset fills the keys the table leaves out."""
    sim = raw.get("sim")
    if isinstance(sim, dict) and sim.get("conditions") == "field":
        raw = apply_conditions(raw, "field", overwrite=False)
    return convert_table(raw, Scenario, source)


def convert_table(raw: dict[str, Any], root: type[T], source: str) -> T:
    """``raw`` (a TOML file's table) as a ``root`` config struct; a mistake raises one
    :class:`ConfigError` line ``SOURCE: KEY: problem (allowed ...)``."""
    try:
        return msgspec.convert(raw, root)
    except msgspec.ValidationError as exc:
        raise ConfigError(f"{source}: {_describe(str(exc), raw, root)}") from None


def apply_conditions(raw: dict[str, Any], name: str, *, overwrite: bool) -> dict[str, Any]:
    """A copy of scenario table ``raw`` with preset ``name``'s keys set: all of them
    (``overwrite``), or only those ``raw`` leaves out. A key whose table is not a table is
    left for validation to report."""
    raw = copy.deepcopy(raw)
    for key, value in conditions_preset(name).items():  # type: ignore[arg-type]
        *tables, leaf = key.split(".")
        node: Any = raw
        for part in tables:
            if not isinstance(node, dict):
                break
            node = node.setdefault(part, {})
        else:
            if isinstance(node, dict) and (overwrite or leaf not in node):
                node[leaf] = value
    return raw


def _describe(message: str, raw: dict[str, Any], root: Any) -> str:
    """Rewrite a msgspec validation message as ``KEY: problem (allowed ...)``."""
    m = _PATH_RE.match(message)
    assert m is not None
    msg, path = m["msg"], (m["path"] or "").lstrip(".")
    key = path
    own = _KEY_IN_MSG_RE.match(msg)
    if own:  # a cross-field check raised in __post_init__ names its key itself
        leaf = own["key"].split(".")[-1]
        key = f"{path}.{leaf}" if path else own["key"]
        msg = own["msg"]
    field = _FIELD_RE.search(msg)
    if field:
        key = f"{path}.{field['field']}" if path else field["field"]
        if msg.startswith("Object contains unknown field"):
            allowed = ", ".join(_allowed_keys(path, root))
            return f"{key}: unknown key (allowed here: {allowed})"
        return f"{key}: missing required key"
    got = _lookup(raw, path)
    if msg.startswith("Expected") and "got" not in msg and got is not _MISSING:
        msg = f"{msg}, got {got!r}"
    if msg.startswith("Invalid enum value"):
        literals = _allowed_literals(path, root)
        msg = f"{msg}" + (f" (allowed: {', '.join(map(repr, literals))})" if literals else "")
    return f"{key or '(top level)'}: {_plain(msg)}"


def _plain(msg: str) -> str:
    return msg.replace("Expected `", "expected `")


_MISSING = object()


def _split(path: str) -> list[str | int]:
    parts: list[str | int] = []
    for token in re.findall(r"[^.\[\]]+|\[\d+\]", path):
        parts.append(int(token[1:-1]) if token.startswith("[") else token)
    return parts


def _lookup(raw: Any, path: str) -> Any:
    node = raw
    for part in _split(path):
        try:
            node = node[part]
        except (KeyError, IndexError, TypeError):
            return _MISSING
    return node


def _struct_at(path: str, root: Any) -> Any:
    """The config type found at ``path`` below ``root`` (struct, or a field's annotation)."""
    tp: Any = root
    for part in _split(path):
        if isinstance(part, int):
            args = typing.get_args(tp)
            tp = args[0] if args else tp
            continue
        info = msgspec.inspect.type_info(tp)
        for f in getattr(info, "fields", ()):
            if f.encode_name == part:
                tp = _unwrap(f.type)
                break
    return tp


def _unwrap(info: Any) -> Any:
    """From msgspec's type info back to something `_struct_at` can walk."""
    if isinstance(info, msgspec.inspect.StructType):
        return info.cls
    if isinstance(info, msgspec.inspect.ListType):
        return list[_unwrap(info.item_type)]  # type: ignore[misc]
    return info


def _allowed_keys(path: str, root: Any) -> list[str]:
    tp = _struct_at(path, root)
    try:
        info = msgspec.inspect.type_info(tp)
    except TypeError:
        return []
    return [f.encode_name for f in getattr(info, "fields", ())]


def _allowed_literals(path: str, root: Any) -> list[Any]:
    parent, _, leaf = path.rpartition(".")
    tp = _struct_at(parent, root)
    try:
        info = msgspec.inspect.type_info(tp)
    except TypeError:
        return []
    for f in getattr(info, "fields", ()):
        if f.encode_name == leaf and isinstance(f.type, msgspec.inspect.LiteralType):
            return list(f.type.values)
    return []
