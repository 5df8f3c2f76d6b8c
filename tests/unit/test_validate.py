"""Received messages: what is dropped, and why."""

import math

import pytest

from flightsw.core.messages import ObstacleEstimate, PlanMsg, StateMsg
from flightsw.core.validate import MAX_PLAN_OBSTACLES, check_message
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


def plan_msg(**kw):
    base = dict(
        sender_id=2, proposer_id=2, epoch=1, score=3.5, t0_s=4.0, step_s=0.5, vehicle_ids=(1, 2),
        waypoints_ne_m=(((0.0, 0.0), (0.0, 1.0)), ((5.0, 0.0), (5.0, 1.0))),
        obstacle_ne_m=(0.0, 30.0), obstacle_vel_ne_m_s=(0.0, -1.0), obstacle_radius_m=3.0,
    )  # fmt: skip
    return PlanMsg(**{**base, **kw})


def other(**kw):
    base = dict(ne_m=(8.0, 40.0), vel_ne_m_s=(1.0, 0.0), radius_m=2.0, uncertainty_margin_m=0.5)
    return ObstacleEstimate(**{**base, **kw})


@pytest.mark.parametrize(
    ("msg", "reason"),
    [
        (plan_msg(), None),
        (plan_msg(more_obstacles=(other(), other(ne_m=(-3.0, 50.0)))), None),
        (plan_msg(obstacle_radius_m=math.nan), "non_finite"),
        (plan_msg(more_obstacles=(other(ne_m=(math.inf, 0.0)),)), "non_finite"),
        (plan_msg(more_obstacles=(other(uncertainty_margin_m=math.nan),)), "non_finite"),
        (plan_msg(more_obstacles=(other(radius_m=-1.0),)), "out_of_range"),
        (plan_msg(more_obstacles=(other(vel_ne_m_s=(500.0, 0.0)),)), "out_of_range"),
        (plan_msg(more_obstacles=(other(ne_m=(2e6, 0.0)),)), "out_of_range"),
        (plan_msg(more_obstacles=(other(uncertainty_margin_m=-0.1),)), "out_of_range"),
        (plan_msg(more_obstacles=(other(),) * MAX_PLAN_OBSTACLES), "bad_plan"),
    ],
)
def test_the_obstacles_of_a_plan_are_checked_each(msg, reason):
    assert check_message(msg, 3, 1) == reason
