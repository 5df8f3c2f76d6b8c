import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from flightsw.core.metrics import d_rms_m, slot_errors_m
from flightsw.core.tshape import fr_to_ne

MODEL = np.array([[3.0, 0.0], [-1.5, 3.0], [-1.5, -3.0]])


def test_d_rms_hand_computed_three_drones():
    # Model: centroid (0, 0); d_c = 3, sqrt(11.25), sqrt(11.25).
    # Scene: (0, 0), (0, 4), (3, 2): centroid (1, 2);
    # d = sqrt(5), sqrt(5), 2.
    scene = np.array([[0.0, 0.0], [0.0, 4.0], [3.0, 2.0]])
    d_c = [3.0, math.sqrt(11.25), math.sqrt(11.25)]
    d = [math.sqrt(5.0), math.sqrt(5.0), 2.0]
    expected = math.sqrt(sum((a - b) ** 2 for a, b in zip(d_c, d, strict=True)))
    assert d_rms_m(scene, MODEL) == pytest.approx(expected, rel=1e-12)
    assert expected == pytest.approx(1.9150, abs=1e-4)


@given(
    heading=st.floats(-math.pi, math.pi),
    shift=st.tuples(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3)),
)
def test_d_rms_zero_for_the_model_anywhere(heading, shift):
    placed = fr_to_ne(MODEL, heading) + np.asarray(shift)
    assert d_rms_m(placed, MODEL) == pytest.approx(0.0, abs=1e-6)


def test_slot_errors_use_the_optimal_assignment():
    slots = np.array([[0.0, 0.0], [10.0, 0.0]])
    errors, slot_of = slot_errors_m(np.array([[9.0, 0.0], [1.0, 0.0]]), slots)
    assert list(slot_of) == [1, 0]
    assert np.allclose(errors, [1.0, 1.0])
