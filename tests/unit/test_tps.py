"""TPS-RPM (λ > 0): recovery of known correspondences, annealing logs, fallbacks."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flightsw.core.assignment import assign_slots
from flightsw.core.formation import column_slots_fr_m, v2_slots_fr_m, v_slots_fr_m
from flightsw.core.tps import TpsRpmParams, tps_rpm
from tests.unit.registration_helpers import deformed_formation, recovery_rate


def centred(slots):
    return slots - slots.mean(axis=0)


V8 = centred(v_slots_fr_m(8, 5.0))
V2_8 = centred(v2_slots_fr_m(8, 5.0))


@pytest.mark.parametrize("name, slots", [("v8", V8), ("two-layer v8", V2_8)])
def test_tps_rpm_recovers_known_permutations(name, slots):
    # 100 seeded cases: affine (rotation ±0.25 rad, scale ±10 %, shear ±0.1, shift ±2 m),
    # smooth warp 0.5 m, noise 0.3 m. Measured: 100/100 for both.
    rate = recovery_rate(lambda x, v: tps_rpm(x, v).slot_of_drone, slots, cases=100)
    assert rate >= 0.97, f"{name}: {rate:.2f}"


def test_tps_rpm_recovers_under_a_strong_warp():
    rate = recovery_rate(lambda x, v: tps_rpm(x, v).slot_of_drone, V2_8, cases=50, warp_m=1.5)
    assert rate >= 0.95


def test_lambda_zero_is_the_optimal_assignment():
    rng = np.random.default_rng(3)
    scene, _ = deformed_formation(V2_8, rng, warp_m=2.0, noise_m=1.0)
    res = tps_rpm(scene, V2_8, TpsRpmParams(lam=0.0))
    slot_of, cost = assign_slots(scene, V2_8)
    assert res.fallback is not None
    assert res.slot_of_drone.tolist() == slot_of.tolist()
    assert res.cost_m2 == pytest.approx(cost)
    assert res.e_tps_m2 == pytest.approx(cost)  # the paper's E_TPS at λ = 0, f = identity
    assert np.array_equal(res.warped_slots_ne_m, V2_8)


def test_annealing_logs():
    rng = np.random.default_rng(7)
    scene, _ = deformed_formation(V8, rng)
    params = TpsRpmParams(lam=1.0, rate=0.9)
    res = tps_rpm(scene, V8, params)
    assert res.fallback is None
    temps = np.array(res.temperatures_m2)
    assert res.iterations == len(res.e_tps_log_m2) == len(res.bending_log) > 10
    assert np.allclose(temps[1:] / temps[:-1], 0.9)
    # Final temperature at the derived floor: (nearest spacing / 10)^2 = 0.25 m^2.
    assert 0.25 <= temps[-1] < 0.25 / 0.9
    assert all(b >= -1e-9 for b in res.bending_log)
    assert res.e_tps_log_m2[-1] < res.e_tps_log_m2[0]
    assert res.warped_slots_ne_m.shape == (8, 2)
    residual = np.linalg.norm(scene - res.warped_slots_ne_m[res.slot_of_drone], axis=1)
    assert residual.max() < 1.5  # the warped model lies on the scene


def test_deterministic():
    rng = np.random.default_rng(11)
    scene, _ = deformed_formation(V2_8, rng)
    a = tps_rpm(scene, V2_8)
    b = tps_rpm(scene, V2_8)
    assert a.slot_of_drone.tolist() == b.slot_of_drone.tolist()
    assert a.e_tps_log_m2 == b.e_tps_log_m2


def test_iteration_cap():
    rng = np.random.default_rng(1)
    scene, _ = deformed_formation(V8, rng)
    res = tps_rpm(scene, V8, TpsRpmParams(max_iterations=5))
    assert res.iterations == 5
    assert sorted(res.slot_of_drone.tolist()) == list(range(8))


@pytest.mark.parametrize("n", [1, 2])
def test_fewer_than_three_drones_fall_back(n):
    slots = V8[:n]
    scene = slots[::-1] + 0.2
    res = tps_rpm(scene, slots)
    assert res.fallback is not None and "3" in res.fallback
    assert res.slot_of_drone.tolist() == assign_slots(scene, slots)[0].tolist()


def test_three_drones_use_tps():
    slots = centred(v_slots_fr_m(3, 5.0))
    scene = slots[[2, 0, 1]] + np.array([[0.3, -0.2], [0.1, 0.4], [-0.2, 0.0]])
    res = tps_rpm(scene, slots)
    assert res.fallback is None
    assert res.slot_of_drone.tolist() == [2, 0, 1]


def test_collinear_slots_fall_back():
    slots = centred(column_slots_fr_m(5, 5.0))
    scene = slots[[1, 0, 2, 4, 3]] + 0.3
    res = tps_rpm(scene, slots)
    assert res.fallback is not None and "collinear" in res.fallback
    assert res.slot_of_drone.tolist() == assign_slots(scene, slots)[0].tolist()


@pytest.mark.parametrize("subset", ["front", "best"])
def test_a_lost_drone_keeps_the_apex_filled(subset):
    rng = np.random.default_rng(5)
    scene, truth = deformed_formation(V2_8, rng)
    keep = truth != 0  # the drone near the apex is lost
    res = tps_rpm(scene[keep], V2_8, TpsRpmParams(subset=subset))
    assert 0 in res.slot_of_drone
    assert len(set(res.slot_of_drone.tolist())) == 7
    if subset == "front":
        assert sorted(res.slot_of_drone.tolist()) == list(range(7))
    assert res.warped_slots_ne_m.shape == (8, 2)


def test_more_drones_than_slots_is_an_error():
    with pytest.raises(ValueError):
        tps_rpm(np.zeros((4, 2)), V8[:3])


@settings(max_examples=25)
@given(seed=st.integers(0, 2**32 - 1), heading=st.floats(-math.pi, math.pi))
def test_on_slots_is_a_fixed_point(seed, heading):
    # Drones exactly on a rotated, shifted model: TPS-RPM maps each to its own slot.
    rng = np.random.default_rng(seed)
    c, s = math.cos(heading), math.sin(heading)
    placed = V2_8 @ np.array([[c, s], [-s, c]]) + rng.uniform(-50, 50, 2)
    perm = rng.permutation(8)
    res = tps_rpm(placed[perm], placed)
    assert res.slot_of_drone.tolist() == perm.tolist()
    assert res.cost_m2 == pytest.approx(0.0, abs=1e-9)
