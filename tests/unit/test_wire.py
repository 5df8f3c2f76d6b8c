"""Ground-station commands on the wire: decoding never raises, and a start whose epoch is far
from the receiver's clock is refused with the reason."""

import pytest

from flightsw.wire import (
    CLOCK_SKEW_MAX_S,
    START_EPOCH_MAX_AHEAD_S,
    START_EPOCH_MAX_PAST_S,
    CommandMsg,
    Rejected,
    clock_skew_problem,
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


@pytest.mark.parametrize("skew_s", [0.0, 0.5, -0.5, CLOCK_SKEW_MAX_S])
def test_a_clock_within_the_skew_window_of_its_peers_may_start(skew_s):
    assert clock_skew_problem({2: skew_s, 3: skew_s + 0.02}) is None


@pytest.mark.parametrize("skew_s", [5.0, -5.0, 60.0, -60.0])
def test_a_clock_off_from_most_of_its_peers_is_refused_with_the_reason(skew_s):
    problem = clock_skew_problem({2: skew_s, 3: skew_s - 0.01})
    side = "ahead of" if skew_s > 0 else "behind"
    assert problem is not None and f"{abs(skew_s):.1f} s {side} vehicle(s) 2, 3" in problem
    assert "synchronise the clocks" in problem


def test_only_the_odd_clock_out_is_refused():
    # Vehicle 3's clock is 5 s ahead: vehicles 1 and 2 each see one peer off, 3 sees both.
    assert clock_skew_problem({2: 0.01, 3: -5.0}) is None  # vehicle 1
    assert clock_skew_problem({1: -0.01, 3: -5.0}) is None  # vehicle 2
    assert clock_skew_problem({1: 5.0, 2: 5.0}) is not None  # vehicle 3
    # Two vehicles apart: neither can tell whose clock is wrong, both refuse.
    assert clock_skew_problem({2: 5.0}) is not None
    assert clock_skew_problem({1: -5.0}) is not None


def test_no_peer_heard_or_a_non_finite_offset_is_no_evidence():
    assert clock_skew_problem({}) is None
    assert clock_skew_problem({2: float("nan"), 3: float("inf")}) is None
