"""Received messages: what is dropped, and why."""

import math

import pytest

from flightsw.core.messages import StateMsg
from flightsw.core.validate import check_message
from tests.unit.perception_helpers import detection


def state_msg(**kw):
    base = dict(sender_id=2, t_s=1.0, pos_ned_m=(0.0, 0.0, -10.0), vel_ned_m_s=(1.0, 0.0, 0.0),
                phase="cruise", slot=1, ready=True)  # fmt: skip
    return StateMsg(**{**base, **kw})


def test_good_messages_pass():
    assert check_message(state_msg(), 3, 1) is None
    assert check_message(detection((0, 0), (10, 0), 1.0, sender_id=3), 3, 1) is None


@pytest.mark.parametrize(
    ("msg", "reason"),
    [
        (state_msg(pos_ned_m=(math.nan, 0.0, 0.0)), "non_finite"),
        (state_msg(vel_ned_m_s=(math.inf, 0.0, 0.0)), "non_finite"),
        (state_msg(go_time_s=math.nan), "non_finite"),
        (state_msg(sender_id=9), "unknown_sender"),
        (state_msg(sender_id=0), "unknown_sender"),
        (state_msg(sender_id=1), "impersonation"),
        (state_msg(v=99), "version"),
        (state_msg(pos_ned_m=(1e9, 0.0, 0.0)), "out_of_range"),
        (detection((0, 0), (10, 0), 1.0, range_offset_m=-20.0, sender_id=2), "bad_range"),
        (detection((0, 0), (10, 0), math.nan, sender_id=2), "non_finite"),
        (detection((0, 0), (10, 0), 1.0, bearing_offset_rad=math.inf, sender_id=2), "non_finite"),
        (detection((0, 0), (10, 0), 1.0, sender_id=7), "unknown_sender"),
        ("a string", "unknown_type"),
        (None, "unknown_type"),
    ],
)
def test_bad_messages_are_named(msg, reason):
    assert check_message(msg, 3, 1) == reason
