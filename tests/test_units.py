"""Unit guessing and the Y-up → Z-up rotation."""

import numpy as np
import pytest

from act_phys.units import UNITS, Y_UP_TO_Z_UP, guess_scale, unit_name


@pytest.mark.parametrize(
    "height,unit",
    [
        (1.7, "m"),  # human in metres
        (0.4, "m"),  # fox in metres
        (40.0, "cm"),  # fox in centimetres (not 1 m in inches)
        (170.0, "cm"),
        (500.0, "cm"),  # dragon in centimetres
        (1700.0, "mm"),
        (0.001, "m"),  # nothing fits: closest to 1 m wins
    ],
)
def test_guess_scale(height, unit):
    scale, name = guess_scale(height)
    assert name == unit
    assert scale == UNITS[unit]


def test_cmu_names_select_cmu_unit():
    scale, name = guess_scale(25.6, names=("Hips", "LHipJoint", "LowerBack"))
    assert name == "cmu"
    assert scale == pytest.approx(0.0254 / 0.45)
    assert unit_name(scale) == "cmu"
    assert unit_name(0.5) == "custom"


def test_y_up_to_z_up_is_a_proper_rotation():
    C = Y_UP_TO_Z_UP
    np.testing.assert_allclose(C @ C.T, np.eye(3))
    assert np.linalg.det(C) == pytest.approx(1.0)
    np.testing.assert_allclose(C @ [0, 1, 0], [0, 0, 1])  # up stays up
    np.testing.assert_allclose(C @ [0, 0, 1], [0, -1, 0])
