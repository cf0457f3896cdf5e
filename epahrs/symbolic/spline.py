"""Natural cubic spline prediction (paper §4; docs/estimator.md, "Prediction and bias").

On a uniform grid, the natural cubic spline (``S''`` = 0 at both ends) through the
last ``n`` values, evaluated one sample past the end, is a fixed linear combination
of those values. The coefficients are computed here once, symbolically: the spline
is built in CasADi from symbolic values (tridiagonal system for the second
derivatives, eqs. of the spline), evaluated at ``t = n``, and differentiated with
respect to the values. The generated C therefore holds a short FIR.

(With ``S''(t_end) = 0`` the last cubic piece is odd about the end point, so the
result is ``2 y_k − y_{k−1}`` for every ``n``: see the tests and docs/estimator.md.)
"""

from __future__ import annotations

import functools

import casadi as ca
import numpy as np


def natural_spline_value(y, t):
    """Value at ``t`` of the natural cubic spline through ``(i, y[i])``, ``i = 0..n−1``.

    ``y`` is a CasADi column of length ``n ≥ 3``; ``t`` a number beyond the last knot
    or inside the last interval (the last cubic piece is used).
    """
    n = y.shape[0]
    if n < 3:
        raise ValueError(f"spline length n must be >= 3, got {n}")
    # Second derivatives M: M0 = M_{n-1} = 0, M_{i-1} + 4 M_i + M_{i+1} = 6 Δ²y_i.
    A = ca.DM.zeros(n, n)
    A[0, 0] = A[n - 1, n - 1] = 1
    rhs = [0]
    for i in range(1, n - 1):
        A[i, i - 1], A[i, i], A[i, i + 1] = 1, 4, 1
        rhs.append(6 * (y[i + 1] - 2 * y[i] + y[i - 1]))
    rhs.append(0)
    M = ca.solve(A, ca.vertcat(*rhs))
    a, b = n - 2, n - 1  # last interval [a, b], unit spacing
    return (
        M[a] * (b - t) ** 3 / 6
        + M[b] * (t - a) ** 3 / 6
        + (y[a] - M[a] / 6) * (b - t)
        + (y[b] - M[b] / 6) * (t - a)
    )


@functools.lru_cache(maxsize=None)
def extrapolation_coefficients(n):
    """Weights ``c`` (oldest first) with ``ŷ_{k+1} = Σ c_i y_{k−n+1+i}``."""
    y = ca.SX.sym("y", n)
    value = natural_spline_value(y, float(n))
    coeffs = ca.Function("c", [y], [ca.jacobian(value, y)])(np.zeros(n))
    # Round off the solve's floating-point dust (|c| < 1e-12) so the FIR is exact.
    return np.round(np.array(coeffs, dtype=float).ravel(), 12) + 0.0


def history_length(n):
    """How many past estimates the spline of length ``n`` weighs: its extrapolation is
    a FIR whose older weights are zero (docs/estimator.md: ``2 x_k − x_{k−1}`` for every
    ``n``), so the state keeps only the last ones."""
    c = extrapolation_coefficients(n)
    return n - int(np.flatnonzero(c)[0])
