"""Quaternion identities (eqs. 1-8, 13-14) over random unit quaternions and vectors."""

import casadi as ca
import numpy as np
import pytest
from conftest import unit_quaternions, vectors
from hypothesis import assume, given

from epahrs.symbolic import quaternion as quat


def same_rotation(p, q, atol=1e-10):
    return np.allclose(p, q, atol=atol) or np.allclose(p, -q, atol=atol)


@given(unit_quaternions())
def test_dcm_is_a_rotation(q):
    C = quat.dcm(q)
    assert np.allclose(C @ C.T, np.eye(3), atol=1e-12)
    assert np.isclose(np.linalg.det(C), 1.0, atol=1e-12)


@given(unit_quaternions(), vectors())
def test_sandwich_product_equals_dcm(q, r):
    """Eq. 3 against eqs. 5/14: q̄ ⊗ [0, r] ⊗ q = [0, C(q) r]."""
    b = quat.product(quat.product(quat.conjugate(q), quat.pure(r)), q)
    assert np.isclose(b[0], 0.0, atol=1e-12)
    assert np.allclose(b[1:], quat.dcm(q) @ r, atol=1e-12)
    assert np.allclose(quat.rotate_to_nav(q, quat.rotate_to_body(q, r)), r, atol=1e-12)


@given(unit_quaternions(), unit_quaternions())
def test_composition_rule(p, q):
    """With b = q̄ r q, C(p ⊗ q) = C(q) C(p) (and R = Cᵀ composes as R(p) R(q))."""
    assert np.allclose(quat.dcm(quat.product(p, q)), quat.dcm(q) @ quat.dcm(p), atol=1e-12)
    assert np.allclose(quat.to_matrix(quat.product(p, q)), quat.to_matrix(p) @ quat.to_matrix(q), atol=1e-12)


def test_composition_order_matters():
    """The other order, C(p ⊗ q) = C(p) C(q), fails for non-commuting rotations."""
    p, q = quat.from_rotvec([0.5, 0, 0]), quat.from_rotvec([0, 0.5, 0])
    assert not np.allclose(quat.dcm(quat.product(p, q)), quat.dcm(p) @ quat.dcm(q), atol=1e-3)


@given(unit_quaternions(), vectors())
def test_xi_identities(q, w):
    """Eq. 13: q ⊗ [0, ω] = Ξ(q) ω, Ξᵀ q = 0, Ξᵀ Ξ = I₃, Ξ Ξᵀ = I₄ − q qᵀ."""
    X = quat.xi(q)
    assert np.allclose(quat.product(q, quat.pure(w)), X @ w, atol=1e-12)
    assert np.allclose(X.T @ q, 0, atol=1e-12)
    assert np.allclose(X.T @ X, np.eye(3), atol=1e-12)
    assert np.allclose(X @ X.T, np.eye(4) - np.outer(q, q), atol=1e-12)


@given(unit_quaternions(), unit_quaternions())
def test_error_quaternion(p, q):
    """Eq. 8: q_e = q1 ⊗ q̄2 is the identity for equal attitudes, and its angle is
    the angle between the two rotations."""
    assert same_rotation(quat.error(q, q), np.array([1.0, 0, 0, 0]), atol=1e-12)
    assert same_rotation(quat.error(-q, q), np.array([1.0, 0, 0, 0]), atol=1e-12)
    R = quat.to_matrix(p).T @ quat.to_matrix(q)
    expected = np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))
    assert np.isclose(quat.angle(quat.error(p, q)), expected, atol=1e-6)


@given(vectors(scale=1.5))
def test_exp_log_roundtrip(v):
    q = quat.exp(v)
    assert np.isclose(np.linalg.norm(q), 1.0, atol=1e-12)
    assert same_rotation(quat.exp(quat.log(q)), q)
    rv = quat.to_rotvec(quat.from_rotvec(v))
    assert np.allclose(rv, v, atol=1e-9)


@pytest.mark.parametrize("real,bound", [("double", 1.2e-12), ("float", 1.2e-8)])
def test_exp_series_error_for_each_precision(real, bound):
    """The series of the kinematic step against cos and sin, up to |v| = π (the
    largest turn a dt may give): within what EXP_HALVINGS promises for each precision."""
    rng = np.random.default_rng(4)
    worst = 0.0
    for angle in np.linspace(0.0, np.pi, 801):
        axis = rng.standard_normal(3)
        axis /= np.linalg.norm(axis)
        exact = np.concatenate([[np.cos(angle)], np.sin(angle) * axis])
        worst = max(worst, np.abs(quat.exp(angle * axis, 1.0, quat.EXP_HALVINGS[real]) - exact).max())
    assert worst <= bound


def test_to_matrix_unit_and_psi():
    """R(q) from the products of q and 2q equals C(q)ᵀ for a unit q; Ψ(q) ω = [0, ω] ⊗ q."""
    rng = np.random.default_rng(5)
    for _ in range(20):
        q, w = quat.normalize(rng.standard_normal(4)), rng.standard_normal(3)
        assert np.abs(quat.to_matrix_unit(q) - quat.to_matrix(q)).max() <= 1e-15
        assert np.abs(quat.psi(q) @ w - quat.product(np.concatenate([[0.0], w]), q)).max() <= 1e-15


def test_exp_is_smooth_at_zero():
    v = ca.SX.sym("v", 3)
    J = ca.Function("J", [v], [ca.jacobian(quat.exp(v), v)])
    assert np.allclose(np.array(J([0, 0, 0])), np.vstack([np.zeros(3), np.eye(3)]))


@given(unit_quaternions())
def test_matrix_and_euler_roundtrip(q):
    assert same_rotation(quat.from_matrix(quat.to_matrix(q)), q)
    assume(abs(quat.to_euler(q)[1]) < np.radians(89.0))  # away from gimbal lock
    assert same_rotation(quat.from_euler(*quat.to_euler(q)), q, atol=1e-8)


def test_euler_convention():
    """ZYX: a yaw of 90° takes body x to N y (north → east in NED)."""
    q = quat.from_euler(0.0, 0.0, np.pi / 2)
    assert np.allclose(quat.rotate_to_nav(q, [1, 0, 0]), [0, 1, 0], atol=1e-12)
    assert np.allclose(quat.to_euler(quat.from_euler(0.1, -0.2, 0.3)), [0.1, -0.2, 0.3])


@given(unit_quaternions(), vectors())
def test_symbolic_and_numeric_agree(q, r):
    """The same functions build SX and MX expressions that evaluate to the numbers."""
    for sym in (ca.SX, ca.MX):
        qs, rs = sym.sym("q", 4), sym.sym("r", 3)
        f = ca.Function("f", [qs, rs], [quat.rotate_to_body(qs, rs), quat.product(qs, quat.pure(rs))])
        b, p = f(q, r)
        assert np.allclose(np.array(b).ravel(), quat.rotate_to_body(q, r), atol=1e-12)
        assert np.allclose(np.array(p).ravel(), quat.product(q, quat.pure(r)), atol=1e-12)
