"""Gauss-Newton on the manifold for any sum of residual terms, from CasADi's AD.

The state is a list of blocks, each a unit quaternion (retraction
``q ⊞ δ = (q ⊗ [1, ½δ]) / |·|``, to first order ``q ⊗ exp(½δ)``) or a Euclidean vector
(``x ⊞ δ = x + δ``). One step linearises every residual in the tangent space,
``r_i(x ⊞ δ) ≈ r_i + J_i δ`` with ``J_i = ∂r_i(x ⊞ δ)/∂δ`` at ``δ = 0`` (AD), and solves
the weighted normal equations

    (Σ_i ω_i J_iᵀ J_i) δ = −Σ_i ω_i J_iᵀ r_i,      ω_i = w_i ρ_i'(‖r_i‖²)

(iteratively reweighted least squares: ``ρ'`` at the current iterate; 1 for a quadratic
loss) by an unrolled ``LDLᵀ`` (``problem.ldl_solve``). It returns the next iterate and
``|δ_q|²``, the attitude step the stopping rule of ``problem.embedded_solve`` rates.
The built-in model's closed form (``problem.gauss_newton_step``) is this step written
out by hand; a test holds them equal to 1e-12.
"""

from __future__ import annotations

import casadi as ca

from ..symbolic.problem import ldl_solve
from ..symbolic.quaternion import normalize, product, xi


def retract(kind, x, d):
    """``x ⊞ δ`` of a block of ``kind`` (``"quaternion"`` or ``"vector"``)."""
    if kind == "quaternion":
        return normalize(product(x, ca.vertcat(1, 0.5 * d)))
    return x + d


def tangent_basis(kind, x):
    """``∂(x ⊞ δ)/∂δ`` at ``δ = 0``: ``½ Ξ(q)`` for a unit quaternion (``q ⊗ [0, ½δ]``,
    orthogonal to ``q``, so the renormalisation does not change it to first order), the
    identity for a vector."""
    return 0.5 * xi(x) if kind == "quaternion" else ca.SX.eye(x.numel())


def tangent_size(kind, x):
    return 3 if kind == "quaternion" else x.numel()


def normal_equations(blocks, terms):
    """``(H, g)`` of the weighted normal equations ``H δ = −g`` at the current iterate,
    ``H`` with its lower triangle only (what ``ldl_solve`` reads).

    ``blocks``: ``(kind, x)`` pairs, ``x`` a purely symbolic SX column; ``terms``:
    ``(weight, residual, loss)`` triples of expressions in those symbols (the weight
    constant in them, the loss a :class:`~epahrs.toolkit.losses.Loss`). The tangent
    Jacobian of each residual is the chain rule ``J = ∂r/∂x · ∂(x ⊞ δ)/∂δ``
    (:func:`tangent_basis`). A singular ``H`` means a block the terms do not
    determine (the model checks test it)."""
    basis = ca.diagcat(*[tangent_basis(kind, x) for kind, x in blocks])
    x_all = ca.vertcat(*[x for _, x in blocks])
    n = basis.shape[1]
    H, g = ca.SX(n, n), ca.SX(n, 1)
    for weight, residual, loss in terms:
        J = ca.jacobian(residual, x_all) @ basis
        omega = weight if loss.quadratic else weight * loss.weight(ca.sumsqr(residual))
        wJ = omega * J
        for i in range(n):
            for j in range(i + 1):
                H[i, j] += ca.dot(wJ[:, i], J[:, j])
        g += wJ.T @ residual
    return H, g


def gauss_newton_step(blocks, terms):
    """One IRLS Gauss-Newton step of :func:`normal_equations`: ``(x⁺ per block,
    |δ_q|²)``."""
    H, g = normal_equations(blocks, terms)
    d = ldl_solve(H, -g)
    out, at, step2 = [], 0, 0
    for kind, x in blocks:
        size = tangent_size(kind, x)
        di = d[at:at + size]
        at += size
        out.append(retract(kind, x, di))
        if kind == "quaternion":
            step2 = ca.sumsqr(di)
    return out, step2
