"""Sensor emulation: geometry, range, field of view and the optional imperfections."""

import math

import numpy as np
import pytest

from flightsw.core.config import SensorConfig
from flightsw.core.tracking import radius_from_edges_m
from sitl.sensor import CLUTTER, SensorEmulator, as_emulated

EXACT = SensorConfig(range_noise_m=0.0, bearing_noise_rad=0.0)


def scan(config, observers, obstacles, radii, heading=0.0, seed=0, t=0.0):
    sensor = SensorEmulator(config, len(observers), np.random.default_rng(seed))
    obs = np.asarray(observers, float)
    return sensor.scan(t, obs, np.zeros_like(obs), np.full(len(obs), heading),
                       np.asarray(obstacles, float), np.asarray(radii, float))  # fmt: skip


def test_noise_free_geometry():
    s = scan(EXACT, [(0.0, 0.0)], [(10.0, 10.0)], [2.0])
    (det,) = s.detections[0]
    assert det.range_m == pytest.approx(math.hypot(10, 10))
    assert det.bearing_rad == pytest.approx(math.pi / 4)
    assert det.left_edge_rad < det.bearing_rad < det.right_edge_rad
    assert radius_from_edges_m(det) == pytest.approx(2.0)
    assert s.labels[0] == [0]


def test_adsb_returns_carry_the_assumed_radius_not_the_true_one():
    """ADS-B carries no size: the fast simulator's returns have the edges of
    ``sensor.adsb_radius_m``, as the agent makes them from the autopilot's reports."""
    cfg = as_emulated(SensorConfig(source="adsb", adsb_radius_m=3.0))
    (det,) = scan(cfg, [(0.0, 0.0)], [(60.0, 10.0)], [9.0]).detections[0]
    assert det.range_m == pytest.approx(math.hypot(60, 10))
    assert radius_from_edges_m(det) == pytest.approx(3.0)


def test_range_counts_to_the_surface():
    near = scan(EXACT, [(0.0, 0.0)], [(0.0, 27.0)], [3.0])  # surface 24 m away
    far = scan(EXACT, [(0.0, 0.0)], [(0.0, 29.0)], [3.0])  # surface 26 m away
    assert len(near.detections[0]) == 1 and far.detections[0] == []


def test_field_of_view():
    cfg = SensorConfig(range_noise_m=0.0, bearing_noise_rad=0.0, fov_deg=90.0)
    ahead = scan(cfg, [(0.0, 0.0)], [(10.0, 0.0)], [1.0], heading=0.0)
    behind = scan(cfg, [(0.0, 0.0)], [(-10.0, 0.0)], [1.0], heading=0.0)
    assert len(ahead.detections[0]) == 1 and behind.detections[0] == []


def test_occlusion_hides_the_obstacle_behind():
    cfg = SensorConfig(range_noise_m=0.0, bearing_noise_rad=0.0, occlusion=True)
    s = scan(cfg, [(0.0, 0.0)], [(0.0, 20.0), (0.0, 8.0)], [2.0, 2.0])
    assert s.labels[0] == [1]
    clear = scan(EXACT, [(0.0, 0.0)], [(0.0, 20.0), (0.0, 8.0)], [2.0, 2.0])
    assert sorted(clear.labels[0]) == [0, 1]


def test_dropout_and_clutter_rates():
    cfg = SensorConfig(dropout=0.3, clutter_per_scan=0.5)
    sensor = SensorEmulator(cfg, 1, np.random.default_rng(5))
    kept = clutter = 0
    for k in range(2000):
        s = sensor.scan(k * 0.1, np.zeros((1, 2)), np.zeros((1, 2)), np.zeros(1),
                        np.array([[0.0, 15.0]]), np.array([2.0]))  # fmt: skip
        kept += s.labels[0].count(0)
        clutter += s.labels[0].count(CLUTTER)
        for det in s.detections[0]:
            assert det.range_m <= cfg.range_m + 1.0
    assert 0.67 < kept / 2000 < 0.73
    assert 0.45 < clutter / 2000 < 0.55


def test_only_carriers_see_and_noise_is_seeded():
    cfg = SensorConfig(carried_by=[2])
    a = scan(cfg, [(0.0, 0.0), (0.0, 1.0)], [(0.0, 10.0)], [1.0], seed=3)
    b = scan(cfg, [(0.0, 0.0), (0.0, 1.0)], [(0.0, 10.0)], [1.0], seed=3)
    assert a.detections[0] == [] and len(a.detections[1]) == 1
    assert a.detections == b.detections
    assert a.detections[1][0].sender_id == 2
