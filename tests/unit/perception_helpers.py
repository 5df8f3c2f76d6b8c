"""Noise-free detections of a point-like obstacle, for tracker tests."""

import math

from flightsw.core.messages import DetectionMsg


def detection(
    observer_ne, obstacle_ne, t_s, sender_id=1, seq=0, radius_m=2.0, observer_vel=(0.0, 0.0),
    range_offset_m=0.0, bearing_offset_rad=0.0,
):  # fmt: skip
    dn, de = obstacle_ne[0] - observer_ne[0], obstacle_ne[1] - observer_ne[1]
    d = math.hypot(dn, de)
    b = math.atan2(de, dn) + bearing_offset_rad
    half = math.asin(min(1.0, radius_m / d))
    return DetectionMsg(
        sender_id=sender_id, seq=seq, t_s=t_s,
        observer_ne_m=tuple(map(float, observer_ne)), observer_vel_ne_m_s=observer_vel,
        range_m=d + range_offset_m, bearing_rad=b, left_edge_rad=b - half, right_edge_rad=b + half,
    )  # fmt: skip
