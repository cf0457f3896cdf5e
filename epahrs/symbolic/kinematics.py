"""Attitude kinematics (paper eq. 9, written scalar-first as in docs/estimator.md).

The paper's eqs. (9)-(11) use a scalar-last quaternion; here the equation is
derived for ``q`` scalar first rotating body vectors into N:

    q̇ = ½ q ⊗ [0, ω] = ½ Ξ(q) ω,                     (eq. 9)

so that body coordinates of a fixed N vector obey d/dt (C(q) r) = −ω × C(q) r.
"""

from __future__ import annotations

import numpy as np

from .quaternion import exp, normalize, numeric, product, xi


@numeric
def qdot(q, omega):
    """Quaternion derivative ``½ q ⊗ [0, ω] = ½ Ξ(q) ω`` (eq. 9), ω in rad/s in B."""
    return 0.5 * (xi(q) @ omega)


@numeric
def step(q, omega, dt):
    """Exact step for a constant body rate: ``q⁺ = q ⊗ exp(½ ω Δt)``, renormalised."""
    return normalize(product(q, exp(0.5 * dt * omega)))


def rk4(q, omega, dt, substeps):
    """Reference RK4 integration of eq. 9 with ``substeps`` steps, in numpy (for tests:
    ``q̇ = ½ q ⊗ [0, ω]`` written out, apart from :func:`qdot`'s ``Ξ``)."""
    w = np.asarray(omega, dtype=float)

    def f(p):
        return 0.5 * np.concatenate([[-p[1:] @ w], p[0] * w + np.cross(p[1:], w)])

    q, h = np.asarray(q, dtype=float), dt / substeps
    for _ in range(substeps):
        k1 = f(q)
        k2 = f(q + 0.5 * h * k1)
        k3 = f(q + 0.5 * h * k2)
        k4 = f(q + h * k3)
        q = q + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return q


__all__ = ["qdot", "step", "rk4"]
