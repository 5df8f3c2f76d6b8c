"""Scenario overrides from the command line: ``--set KEY=VALUE``, repeatable.

Keys are dotted as in the scenario TOML file (``swarm.max_speed_m_s=2``, ``method.lambda=0.5``,
``obstacles[0].radius_m=4``); values are in TOML syntax, a bare word is a string.
``sim.conditions=field`` (or ``ideal``) first sets every key of that preset, whatever the
scenario said; the other assignments then apply. The result
is validated exactly like a scenario file, so a mistake is one line naming the key and what is
allowed. ``flightsw sim``, ``flightsw replay`` and the tools share this one definition.
"""

from __future__ import annotations

import argparse
import tomllib
from collections.abc import Sequence
from typing import Any

import msgspec

from flightsw.core.config import Scenario
from flightsw.errors import UsageError
from flightsw.scenario_file import apply_conditions, scenario_from_mapping


def add_set_argument(parser: argparse.ArgumentParser, help_text: str | None = None) -> None:
    """The shared ``--set KEY=VALUE`` flag (repeatable), into ``args.overrides``."""
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help=help_text
        or "change a scenario key (dotted, as in the TOML file: swarm.max_speed_m_s=2, "
        "method.lambda=0.5, sim.conditions=field); repeatable",
    )


def apply_overrides(scenario: Scenario, assignments: Sequence[str]) -> Scenario:
    """``scenario`` with ``KEY=VALUE`` assignments applied (dotted keys as in the TOML file,
    ``method.lambda=0.5``, ``obstacles[0].radius_m=4``; values in TOML syntax, a bare word
    is a string), validated like a scenario file: errors name the key."""
    raw = msgspec.to_builtins(scenario)
    parsed = []
    for item in assignments:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise UsageError(f"--set {item!r}: expected KEY=VALUE")
        parsed.append((key, _parse_value(text.strip())))
    for key, value in parsed:
        # A conditions preset first sets all its keys; the other assignments then win.
        if _key_parts(key) == ["sim", "conditions"] and value in ("ideal", "field"):
            raw = apply_conditions(raw, value, overwrite=True)
    for key, value in parsed:
        _assign(raw, key, value)
    return scenario_from_mapping(raw, source="--set")


def _parse_value(text: str) -> Any:
    try:
        return tomllib.loads(f"value = {text}")["value"]
    except tomllib.TOMLDecodeError:
        return text


def _key_parts(key: str) -> list[str | int]:
    parts: list[str | int] = []
    for token in key.replace("[", ".[").split("."):
        if not token:
            continue
        if token.startswith("[") and token.endswith("]") and token[1:-1].isdigit():
            parts.append(int(token[1:-1]))
        elif token.isdigit():
            parts.append(int(token))
        else:
            parts.append(token)
    return parts


def _assign(raw: dict[str, Any], key: str, value: Any) -> None:
    parts = _key_parts(key)
    if not parts:
        raise UsageError(f"--set {key!r}: empty key")
    node: Any = raw
    for depth, part in enumerate(parts):
        last = depth == len(parts) - 1
        here = ".".join(str(p) for p in parts[: depth + 1])
        if isinstance(part, int):
            if not isinstance(node, list) or not 0 <= part < len(node):
                raise UsageError(f"--set {key}: {here}: no such list element")
        elif not isinstance(node, dict):
            raise UsageError(f"--set {key}: {here}: not a table")
        if last:
            node[part] = value
        else:
            if isinstance(part, str) and part not in node:
                node[part] = {}  # the loader reports an unknown table by its key
            node = node[part]
