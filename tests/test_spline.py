"""Natural cubic spline prediction: symbolic coefficients against scipy."""

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from epahrs.symbolic.spline import extrapolation_coefficients


@pytest.mark.parametrize("n", [3, 4, 5, 8, 12])
def test_coefficients_match_scipy_natural_spline(n):
    rng = np.random.default_rng(n)
    y = rng.standard_normal((n, 7))
    t = np.arange(n, dtype=float)
    ref = CubicSpline(t, y, bc_type="natural", extrapolate=True)(float(n))
    assert np.allclose(extrapolation_coefficients(n) @ y, ref, atol=1e-12)


@pytest.mark.parametrize("n", [3, 6, 10])
def test_natural_end_condition_gives_linear_extrapolation(n):
    """With S'' = 0 at the end, one step ahead is 2 y_k − y_{k−1}."""
    expected = np.zeros(n)
    expected[-2:] = [-1.0, 2.0]
    assert np.array_equal(extrapolation_coefficients(n), expected)


def test_rejects_short_spline():
    with pytest.raises(ValueError, match="n must be >= 3"):
        extrapolation_coefficients(2)
