"""Kinematics (eq. 9 scalar first): sign convention and the exact discrete step."""

import numpy as np
from conftest import unit_quaternions, vectors
from hypothesis import given

from epahrs.symbolic import kinematics, quaternion as quat


@given(unit_quaternions(), vectors(scale=3.0), vectors())
def test_body_vector_rotates_against_the_body(q, w, r):
    """d/dt (C(q) r) = −ω × (C(q) r), by central differences along q̇ = ½ q ⊗ [0, ω]."""
    h = 1e-6
    qp = quat.normalize(q + h * kinematics.qdot(q, w))
    qm = quat.normalize(q - h * kinematics.qdot(q, w))
    deriv = (quat.rotate_to_body(qp, r) - quat.rotate_to_body(qm, r)) / (2 * h)
    b = quat.rotate_to_body(q, r)
    assert np.allclose(deriv, -np.cross(w, b), atol=1e-6 * (1 + np.linalg.norm(r)))


@given(unit_quaternions(), vectors(scale=3.0))
def test_exact_step_matches_fine_rk4(q, w):
    dt = 0.05
    exact = kinematics.step(q, w, dt)
    ref = kinematics.rk4(q, w, dt, 200)
    assert np.isclose(np.linalg.norm(exact), 1.0, atol=1e-14)
    assert np.allclose(exact, ref, atol=1e-10)


def test_step_composes_with_constant_rate():
    q = quat.from_euler(0.3, -0.2, 1.0)
    w = np.array([0.4, -0.1, 0.7])
    two = kinematics.step(kinematics.step(q, w, 0.1), w, 0.1)
    assert np.allclose(two, kinematics.step(q, w, 0.2), atol=1e-14)
