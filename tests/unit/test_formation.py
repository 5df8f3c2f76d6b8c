import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.distance import pdist

from flightsw.core.config import SwarmConfig
from flightsw.core.formation import formation_slots_fr_m, min_pairwise_distance_m, v2_slots_fr_m
from flightsw.core.tshape import TShape, fr_to_ne, heading_rad, ne_to_fr

FORMATIONS = ["v", "v2", "line", "echelon", "column", "grid"]


def swarm(formation: str, size: int, spacing_m: float, min_sep: float = 2.0) -> SwarmConfig:
    return SwarmConfig(
        size=size, formation=formation, spacing_m=spacing_m, min_separation_m=min_sep
    )


@given(
    formation=st.sampled_from(FORMATIONS),
    size=st.integers(1, 64),
    spacing_m=st.floats(2.0, 30.0),
)
def test_slots_distinct_and_separated(formation, size, spacing_m):
    cfg = swarm(formation, size, spacing_m)
    slots = formation_slots_fr_m(cfg)
    assert slots.shape == (size, 2)
    assert np.all(np.isfinite(slots))
    # Every formation keeps neighbours exactly `spacing_m` apart or more.
    assert min_pairwise_distance_m(slots) >= spacing_m - 1e-9 >= cfg.min_separation_m - 1e-9
    assert np.allclose(slots.mean(axis=0), 0.0, atol=1e-9), "slots are about their centroid"


@pytest.mark.parametrize("formation", ["v", "v2", "echelon", "column", "grid"])
def test_apex_is_slot_zero_and_in_front(formation):
    slots = formation_slots_fr_m(swarm(formation, 8, 8.0))
    assert slots[0, 0] == pytest.approx(slots[:, 0].max())


def test_v2_is_the_papers_two_layer_v_of_eight():
    d = 8.0 / math.sqrt(2.0)
    expected = {
        (0, 0), (-d, d), (-d, -d), (-2 * d, 0), (-2 * d, 2 * d), (-2 * d, -2 * d),
        (-3 * d, d), (-3 * d, -d),
    }  # fmt: skip
    got = {tuple(np.round(p, 9)) for p in v2_slots_fr_m(8, 8.0)}
    assert got == {tuple(np.round(p, 9)) for p in expected}


def test_echelon_steps_back_and_right_at_45_degrees():
    d = 8.0 / math.sqrt(2.0)
    slots = formation_slots_fr_m(swarm("echelon", 3, 8.0))
    assert np.allclose(np.diff(slots, axis=0), [[-d, d], [-d, d]])


def test_explicit_slots_are_used_and_centred():
    cfg = SwarmConfig(size=3, slots_fr_m=[[0, 0], [-6, -6], [-6, 6]])
    slots = formation_slots_fr_m(cfg)
    assert np.allclose(slots, np.array([[0, 0], [-6, -6], [-6, 6]]) - [-4.0, 0.0])


@given(
    formation=st.sampled_from(FORMATIONS),
    size=st.integers(2, 20),
    heading=st.floats(-math.pi, math.pi),
    ref=st.tuples(st.floats(-1e4, 1e4), st.floats(-1e4, 1e4)),
)
def test_tshape_rotation_keeps_the_shape(formation, size, heading, ref):
    slots = formation_slots_fr_m(swarm(formation, size, 8.0))
    placed = TShape(slots, np.asarray(ref), heading).slots_ne_m()
    assert np.allclose(pdist(placed), pdist(slots), atol=1e-6)
    assert np.allclose(placed.mean(axis=0), ref, atol=1e-6), "reference is the centroid"
    assert np.allclose(ne_to_fr(placed - np.asarray(ref), heading), slots, atol=1e-6)


def test_heading_and_forward_right_axes():
    # Heading east: forward is east, right is south.
    h = heading_rad(np.array([0.0, 0.0]), np.array([0.0, 10.0]))
    assert h == pytest.approx(math.pi / 2)
    assert np.allclose(fr_to_ne(np.array([1.0, 0.0]), h), [0.0, 1.0], atol=1e-12)
    assert np.allclose(fr_to_ne(np.array([0.0, 1.0]), h), [-1.0, 0.0], atol=1e-12)
