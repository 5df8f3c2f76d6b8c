"""The counting of tools/tps_in_flight.py: TPS-RPM against the optimal assignment on hand-made
scenes where the two must agree or must differ."""

from __future__ import annotations

import numpy as np

from flightsw.core.assignment import active_slots_fr_m, assign_slots, assignment_cost_m2
from flightsw.core.formation import v_slots_fr_m
from flightsw.core.tps import TpsRpmParams, tps_rpm
from tools import tps_in_flight

LAM = 0.5
SPACING_M = 8.0


def v5_slots_m() -> np.ndarray:
    """A V of five about its centroid, (forward, right) metres, apex first."""
    return active_slots_fr_m(v_slots_fr_m(5, SPACING_M), 5)


def mirrored_stretched_v5_m() -> np.ndarray:
    """The V turned back to front and stretched 1.5 along the route: an affine image of the
    model with drone i the image of slot i. A TPS matches it exactly (zero residual, zero
    bending) with that correspondence or its left-right mirror (the V is symmetric), while
    the nearest slots are another assignment, cheaper in motion."""
    return v5_slots_m() @ np.diag([-1.5, 1.0])


def test_affine_image_must_differ_from_the_optimal_assignment():
    slots = v5_slots_m()
    scene = mirrored_stretched_v5_m()
    mirror = np.array([0, 2, 1, 4, 3])  # right and left wings exchanged
    # The premises, from the core functions themselves.
    tps = tps_rpm(scene, slots, TpsRpmParams(lam=LAM))
    optimal, optimal_cost_m2 = assign_slots(scene, slots)
    assert tps.fallback is None
    assert abs(tps.e_tps_m2) < 1e-6
    assert any(np.array_equal(tps.slot_of_drone, p) for p in (np.arange(5), mirror))
    tps_cost_m2 = assignment_cost_m2(scene, slots, tps.slot_of_drone)
    assert optimal_cost_m2 < min(
        assignment_cost_m2(scene, slots, p) for p in (np.arange(5), mirror)
    )
    # The counting.
    c = tps_in_flight.compare_registration(scene, slots, LAM, repeats=2)
    assert c.differs and c.costlier
    assert np.array_equal(c.optimal_slot_of_drone, optimal)
    assert c.tps_cost_m2 == tps_cost_m2
    assert len(c.tps_wall_us) == len(c.optimal_wall_us) == 2
    assert min(c.tps_wall_us) > 0.0 and min(c.optimal_wall_us) > 0.0


def test_scenes_that_must_agree():
    slots = v5_slots_m()
    rng = np.random.default_rng(3)
    near = slots + rng.uniform(-0.3, 0.3, slots.shape)  # each drone 0.4 m at most from its slot
    agree = [
        tps_in_flight.compare_registration(slots, slots, LAM),  # in formation
        tps_in_flight.compare_registration(near, slots, LAM),
        # λ = 0 is the optimal assignment by definition, whatever the scene.
        tps_in_flight.compare_registration(mirrored_stretched_v5_m(), slots, 0.0),
    ]
    for c in agree:
        assert not c.differs and not c.costlier and not c.leader_differs
        assert np.array_equal(c.optimal_slot_of_drone, np.arange(5)) or c.tps_fallback
    assert agree[2].tps_fallback is not None


def test_count_differences_counts_the_differing_registrations():
    slots = v5_slots_m()
    scene = mirrored_stretched_v5_m()
    comps = [
        tps_in_flight.compare_registration(slots, slots, LAM),
        tps_in_flight.compare_registration(scene, slots, LAM),
        tps_in_flight.compare_registration(scene, slots, 0.0),
    ]
    counted = tps_in_flight.count_differences(comps)
    assert counted["registrations"] == 3
    assert counted["differ"] == 1
    assert counted["differ_costlier"] == 1
    # Whether the apex changes hands: the optimal assignment keeps slot 0 on a drone other
    # than drone 0 exactly when its apex holder differs from TPS-RPM's (drone 0).
    optimal, _ = assign_slots(scene, slots)
    assert counted["leader_differs"] == int(optimal[0] != 0)
    excess_m2 = comps[1].tps_cost_m2 - comps[1].optimal_cost_m2
    assert counted["excess_cost_m2_median"] == excess_m2 == counted["excess_cost_m2_max"]
    assert counted["tps_fallbacks"] == 1
    assert counted["tps_wall"]["calls"] == counted["optimal_wall"]["calls"] == 3
    assert counted["tps_wall"]["median_us"] > 0.0


def test_nothing_to_count():
    counted = tps_in_flight.count_differences([])
    assert counted["registrations"] == counted["differ"] == 0
    assert counted["excess_cost_m2_median"] is None
    assert counted["tps_wall"]["median_us"] is None
