"""Fuzzing the scenario loader and the mock autopilot's MAVLink handling (the properties are
in ``tools/fuzz/targets.py``; ``make fuzz`` also runs them under atheris for minutes).

Bounded for CI (a few hundred examples per target, derandomised).
"""

from __future__ import annotations

import copy
import logging
import tomllib

import pytest
from hypothesis import given
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mav

from tests.conftest import SCENARIOS
from tests.unit.fuzz_settings import FUZZ
from tools.fuzz.targets import (
    COMMANDS,
    MOCK_MESSAGES,
    mock_messages,
    pack_message,
    scenario_mapping,
    scenario_text,
)

TEXT = (SCENARIOS / "demo_v3.toml").read_bytes()
RAW = tomllib.loads(TEXT.decode())

toml_values = st.recursive(
    st.integers(-3, 3) | st.floats(-10.0, 10.0) | st.sampled_from([1e308, -1e308, -1.0, 1e-320])
    | st.none() | st.booleans() | st.integers(-(2**70), 2**70) | st.text(max_size=12)
    | st.floats(),
    lambda inner: st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=8), inner,
                                                               max_size=4),
    max_leaves=20,
)  # fmt: skip


def _paths(tree, prefix=()):
    """Every (path, value) in a nested mapping of lists and tables."""
    items = tree.items() if isinstance(tree, dict) else enumerate(tree)
    for key, value in items:
        yield (*prefix, key), value
        if isinstance(value, dict | list):
            yield from _paths(value, (*prefix, key))


PATHS = [path for path, _ in _paths(RAW)]


@st.composite
def mutated_mapping(draw) -> dict:
    """demo_v3's tables with up to three changes: a value replaced by any value, a key
    dropped, an unknown key added."""
    raw = copy.deepcopy(RAW)
    for _ in range(draw(st.integers(1, 3))):
        path = draw(st.sampled_from(PATHS))
        parent = raw
        try:
            for key in path[:-1]:
                parent = parent[key]
            how = draw(st.sampled_from(["replace", "replace", "drop", "add"]))
            if how == "replace":
                parent[path[-1]] = draw(toml_values)
            elif how == "drop" and isinstance(parent, dict):
                parent.pop(path[-1], None)
            elif isinstance(parent, dict):
                parent[draw(st.text(max_size=8))] = draw(toml_values)
        except (KeyError, IndexError, TypeError):
            pass  # an earlier change removed or replaced the way there
    return raw


@FUZZ
@given(mutated_mapping())
def test_a_mutated_scenario_loads_or_fails_naming_the_file(raw):
    scenario_mapping(raw)


@FUZZ
@given(st.integers(0, len(TEXT)), st.integers(0, 40), st.binary(max_size=12))
def test_scenario_text_with_bytes_cut_and_inserted_loads_or_fails_naming_the_file(at, cut, junk):
    scenario_text(TEXT[:at] + junk + TEXT[at + cut :])


numbers = st.floats() | st.sampled_from([0.0, 1.0, 4.0, 6.0, 65536.0, 2.0**31, 1e30, -1.0])


@st.composite
def datagrams(draw) -> bytes:
    """A well-formed frame of a message the mock acts on, sometimes with a byte flipped, cut
    short or followed by junk."""
    frame = pack_message(
        draw(st.integers(0, len(MOCK_MESSAGES) - 1)),
        draw(st.lists(numbers, min_size=1, max_size=8)),
        draw(st.integers(-1, len(COMMANDS) - 1)),
    )
    how = draw(st.sampled_from(["as is", "as is", "as is", "flip", "cut", "junk"]))
    if how == "flip":
        i = draw(st.integers(0, len(frame) - 1))
        frame = frame[:i] + bytes([frame[i] ^ draw(st.integers(1, 255))]) + frame[i + 1 :]
    elif how == "cut":
        frame = frame[: draw(st.integers(0, len(frame) - 1))]
    elif how == "junk":
        frame = frame + draw(st.binary(min_size=1, max_size=20))
    return frame


@FUZZ
@given(st.lists(datagrams(), min_size=1, max_size=25))
def test_mavlink_to_the_mock_is_handled_counted_or_dropped_and_it_flies_on(batch):
    logging.disable(logging.WARNING)  # refused parameters are logged; thousands of them here
    try:
        mock_messages(batch)
    finally:
        logging.disable(logging.NOTSET)


def test_a_message_interval_asked_for_a_message_id_past_uint16_is_denied():
    """Found by the fuzzer: MESSAGE_INTERVAL's message_id is a uint16, and packing the reply
    raised out of the mock's receive loop (which would have stopped every vehicle)."""
    gcs = mav.MAVLink(None, srcSystem=255, srcComponent=190)
    ask = mav.MAVLink_command_long_message(1, 1, mav.MAV_CMD_GET_MESSAGE_INTERVAL, 0,
                                           70000.0, 0, 0, 0, 0, 0, 0)  # fmt: skip
    assert mock_messages([ask.pack(gcs)]).rx_messages == 1


@pytest.mark.parametrize("kind", MOCK_MESSAGES)
def test_each_message_the_mock_acts_on_can_be_packed(kind):
    frame = pack_message(MOCK_MESSAGES.index(kind), [1.0])
    assert mav.MAVLink(None).decode(bytearray(frame)).get_type() == kind
