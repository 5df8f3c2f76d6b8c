"""Ground-station commands on the wire: decoding never raises, and a start whose epoch is far
from the receiver's clock is refused with the reason."""

import pytest

from flightsw.wire import (
    START_EPOCH_MAX_AHEAD_S,
    START_EPOCH_MAX_PAST_S,
    CommandMsg,
    Rejected,
    decode_command,
    encode,
    start_epoch_problem,
)

NOW = 1_765_000_000.0


def test_a_start_round_trips_with_its_epoch():
    msg = CommandMsg(seq=3, command="start", epoch_unix_s=NOW + 2.0)
    assert decode_command(encode(msg)) == msg


@pytest.mark.parametrize(
    "payload",
    [b'{"type":"command","seq":1,"command":"start","epoch_unix_s":NaN}',
     b'{"type":"command","seq":1,"command":"start","epoch_unix_s":"soon"}',
     b'{"type":"command","seq":1,"command":"fly_away"}', b"\xff\x00"],
)  # fmt: skip
def test_malformed_commands_are_rejected_not_raised(payload):
    assert isinstance(decode_command(payload), Rejected)


@pytest.mark.parametrize("lead_s", [0.0, 2.0, -START_EPOCH_MAX_PAST_S, START_EPOCH_MAX_AHEAD_S])
def test_a_start_near_the_receivers_clock_is_obeyed(lead_s):
    assert start_epoch_problem(NOW + lead_s, NOW) is None


@pytest.mark.parametrize(
    "epoch",
    [1e308, -1e308, NOW + START_EPOCH_MAX_AHEAD_S + 1.0, NOW - START_EPOCH_MAX_PAST_S - 1.0],
)
def test_a_start_far_from_the_receivers_clock_is_refused_with_the_reason(epoch):
    problem = start_epoch_problem(epoch, NOW)
    assert problem is not None and "clock" in problem and "allowed" in problem


def test_a_start_without_an_epoch_is_refused():
    assert start_epoch_problem(None, NOW) == "no epoch"
