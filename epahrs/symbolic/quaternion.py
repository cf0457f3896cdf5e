"""Quaternion algebra (paper eqs. 1-8, 13-14) in the convention of docs/estimator.md, "Conventions".

``q = [q0, q1, q2, q3]``, scalar first, Hamilton product, unit norm.
A vector ``r`` given in the navigation frame N has body coordinates
``b = q̄ ⊗ r ⊗ q = C(q) r`` (eqs. 3, 5, 14); ``q`` rotates body vectors into N.

Every function accepts CasADi ``SX``/``MX``/``DM`` expressions, in which case it
returns an expression of the same kind, or plain numbers (lists, numpy arrays), in
which case it returns numpy arrays.
"""

from __future__ import annotations

import functools
import math

import casadi as ca
import numpy as np

from . import scalar


def numeric(fn):
    """Let a CasADi-expression function also take and return numpy values (a float
    for a scalar result, a 1-D array for a column)."""

    @functools.wraps(fn)
    def wrapper(*args):
        if any(isinstance(a, (ca.SX, ca.MX, ca.DM)) for a in args):
            return fn(*args)
        out = fn(*(ca.DM(np.asarray(a, dtype=float)) for a in args))
        arr = np.array(ca.DM(out), dtype=float)
        if arr.shape == (1, 1):
            return float(arr[0, 0])
        return arr.ravel() if arr.shape[1] == 1 else arr

    return wrapper


def _vec(q):
    return q[1:4]


@numeric
def skew(v):
    """Cross-product matrix ``[v×]`` so that ``[v×] u = v × u``."""
    return ca.vertcat(
        ca.horzcat(0, -v[2], v[1]),
        ca.horzcat(v[2], 0, -v[0]),
        ca.horzcat(-v[1], v[0], 0),
    )


@numeric
def product(p, q):
    """Hamilton product ``p ⊗ q`` (eq. 1)."""
    p0, pv = p[0], _vec(p)
    q0, qv = q[0], _vec(q)
    return ca.vertcat(p0 * q0 - ca.dot(pv, qv), p0 * qv + q0 * pv + ca.cross(pv, qv))


@numeric
def conjugate(q):
    """Conjugate ``q̄ = [q0, −qv]`` (eq. 2); the inverse of a unit quaternion."""
    return ca.vertcat(q[0], -_vec(q))


@numeric
def pure(v):
    """The pure quaternion ``[0, v]`` of a 3-vector."""
    return ca.vertcat(0, v)


@numeric
def normalize(q):
    """``q / |q|`` (one division)."""
    return q * scalar.inverse_norm(q)


@numeric
def dcm(q):
    """``C(q) = (q0² − qvᵀqv) I + 2 qv qvᵀ − 2 q0 [qv×]`` (eqs. 5, 14): N → body."""
    q0, qv = q[0], _vec(q)
    return (q0**2 - ca.dot(qv, qv)) * ca.DM.eye(3) + 2 * (qv @ qv.T) - 2 * q0 * skew(qv)


@numeric
def rotate_to_body(q, r):
    """Body coordinates ``C(q) r`` of a vector ``r`` given in N (eq. 3)."""
    return dcm(q) @ r


@numeric
def rotate_unit_to_body(q, r):
    """``C(q) r`` for a unit ``q``, without forming ``C``: with ``t = 2 qv × r``,
    ``r − q0 t + qv × t`` (30 operations against 50 through :func:`dcm`, for a
    single vector; for a ``q`` off the unit sphere it is not ``C(q) r``)."""
    q0, qv = q[0], _vec(q)
    t = 2 * ca.cross(qv, r)
    return r - q0 * t + ca.cross(qv, t)


@numeric
def rotate_to_nav(q, b):
    """Navigation coordinates ``C(q)ᵀ b = q ⊗ b ⊗ q̄`` of a body vector."""
    return dcm(q).T @ b


@numeric
def to_matrix_unit(q):
    """``R(q) = C(q)ᵀ`` (body → N) for a unit ``q``, from the nine products of ``q``
    with ``2q``: ``R = I + 2 q0 [qv×] + 2 [qv×]²`` (for a ``q`` off the unit sphere it
    is not ``to_matrix(q)``)."""
    q0, q1, q2, q3 = q[0], q[1], q[2], q[3]
    t1, t2, t3 = 2 * q1, 2 * q2, 2 * q3
    x1, y2, z3, x2, x3, y3 = q1 * t1, q2 * t2, q3 * t3, q1 * t2, q1 * t3, q2 * t3
    w1, w2, w3 = q0 * t1, q0 * t2, q0 * t3
    return ca.vertcat(
        ca.horzcat(1 - y2 - z3, x2 - w3, x3 + w2),
        ca.horzcat(x2 + w3, 1 - x1 - z3, y3 - w1),
        ca.horzcat(x3 - w2, y3 + w1, 1 - x1 - y2),
    )


@numeric
def xi(q):
    """``Ξ(q)`` (eq. 13), the 4×3 matrix with ``q ⊗ [0, ω] = Ξ(q) ω``.

    It satisfies ``Ξᵀ q = 0``, ``Ξᵀ Ξ = |q|² I₃`` and ``Ξ Ξᵀ = |q|² I₄ − q qᵀ``.
    """
    q0, qv = q[0], _vec(q)
    return ca.vertcat(-qv.T, q0 * ca.DM.eye(3) + skew(qv))


@numeric
def psi(q):
    """``Ψ(q)``, the 4×3 matrix with ``[0, ω] ⊗ q = Ψ(q) ω``: :func:`xi`'s twin for a
    perturbation on the left, ``Ψ(q) = Ξ(q) C(q)``; ``Ψᵀ q = 0``, ``Ψᵀ Ψ = |q|² I₃``."""
    q0, qv = q[0], _vec(q)
    return ca.vertcat(-qv.T, q0 * ca.DM.eye(3) - skew(qv))


@numeric
def error(q1, q2):
    """Error quaternion ``q_e = q1 ⊗ q̄2`` (eq. 8)."""
    return product(q1, conjugate(q2))


@numeric
def angle(q):
    """Rotation angle ``2·acos(|q0|)`` of a unit quaternion, in [0, π], computed as
    ``2·atan2(|qv|, |q0|)`` (the same for unit q, and accurate near zero)."""
    return 2 * ca.atan2(ca.norm_2(_vec(q)), ca.fabs(q[0]))


#: Halvings of :func:`exp`'s argument, by the precision its result is wanted in: the
#: series to x¹² at ``|v|/4`` is within 1.2e-12 of ``[cos|v|, sin|v| v/|v|]`` for
#: ``|v| ≤ π`` (double), at ``|v|/2`` within 1.2e-8 (float, whose rounding is 6e-8),
#: one squaring less (tested).
EXP_HALVINGS = {"double": 2, "float": 1}


@numeric
def exp(v, scale=1.0, halvings=EXP_HALVINGS["double"]):
    """``exp([0, v]) = [cos|v|, sin|v| v/|v|]``: the rotation by angle ``2|v|``; of
    ``scale·v`` for a scalar ``scale`` (one product more, not three).

    Computed without libm, so the generated C needs none: the Taylor series of
    ``cos`` and ``sin(x)/x`` (to x¹², by Horner's rule on the coefficients: no
    division) at ``u = v/2^halvings``, then as many quaternion squarings
    (``[w, u]² = [w² − |u|², 2wu]``); the error for ``|v| ≤ π``: :data:`EXP_HALVINGS`.
    The vector part stays ``s·u`` with a scalar ``s`` (``sin(x)/x``, then ``2ws`` at
    each squaring, ``|s u|² = s² |u|²``): three products by ``u`` at the end, not at
    each squaring. Smooth and differentiable at ``v = 0``.
    """
    u = (scale * (1.0 / 2**halvings)) * v
    n2 = ca.dot(u, u)
    cos, sinc = 1.0 / math.factorial(12), 1.0 / math.factorial(13)
    for k in range(5, -1, -1):  # Horner in |u|² on the coefficients (−1)^k/(2k)!, (−1)^k/(2k+1)!
        cos = (-1) ** k / math.factorial(2 * k) + n2 * cos
        sinc = (-1) ** k / math.factorial(2 * k + 1) + n2 * sinc
    w, s = cos, sinc
    for _ in range(int(halvings)):
        w, s = w * w - (s * s) * n2, 2 * w * s
    return ca.vertcat(w, s * u)


@numeric
def log(q):
    """Inverse of :func:`exp` for a unit quaternion: ``v`` with ``exp(v) = q``."""
    qv = _vec(q)
    s = ca.norm_2(qv)
    half = ca.atan2(s, q[0])
    return ca.if_else(s < 1e-12, 1 / q[0], half / (s + 1e-300)) * qv


@numeric
def from_rotvec(v):
    """The unit quaternion rotating by angle ``|v|`` about ``v/|v|``."""
    return exp(v / 2)


@numeric
def to_rotvec(q):
    """Rotation vector ``2 log(q)`` (angle times axis)."""
    return 2 * log(q)


@numeric
def to_matrix(q):
    """Rotation matrix body → N, ``R(q) = C(q)ᵀ``."""
    return dcm(q).T


@numeric
def from_matrix(R):
    """Unit quaternion (``q0 ≥ 0``) whose body → N rotation matrix is ``R``.

    Shepperd's method: the best-conditioned of four linear candidates (chosen with
    ``if_else``, so it is symbolic too), then one normalisation.
    """
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    cands = [
        ca.vertcat(1 + tr, R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]),
        ca.vertcat(R[2, 1] - R[1, 2], 1 + 2 * R[0, 0] - tr, R[0, 1] + R[1, 0], R[0, 2] + R[2, 0]),
        ca.vertcat(R[0, 2] - R[2, 0], R[0, 1] + R[1, 0], 1 + 2 * R[1, 1] - tr, R[1, 2] + R[2, 1]),
        ca.vertcat(R[1, 0] - R[0, 1], R[0, 2] + R[2, 0], R[1, 2] + R[2, 1], 1 + 2 * R[2, 2] - tr),
    ]
    keys = [tr, R[0, 0], R[1, 1], R[2, 2]]
    best, best_key = cands[0], keys[0]
    for cand, key in zip(cands[1:], keys[1:]):
        better = key > best_key
        best = ca.if_else(better, cand, best)
        best_key = ca.if_else(better, key, best_key)
    q = normalize(best)
    return ca.if_else(q[0] < 0, -q, q)


def from_euler(roll, pitch, yaw):
    """Unit quaternion of ZYX Euler angles (rad): ``R = Rz(yaw) Ry(pitch) Rx(roll)``."""
    qx = from_rotvec([roll, 0.0, 0.0])
    qy = from_rotvec([0.0, pitch, 0.0])
    qz = from_rotvec([0.0, 0.0, yaw])
    return product(qz, product(qy, qx))


@numeric
def to_euler(q):
    """ZYX Euler angles ``(roll, pitch, yaw)`` in rad of a unit quaternion.

    Singular at pitch = ±90° (gimbal lock), where only roll ∓ yaw is defined.
    Written with the libm-free ``atan2``/``asin`` of :mod:`.scalar`, so the generated
    C getter needs only ``sqrt``.
    """
    q0, q1, q2, q3 = q[0], q[1], q[2], q[3]
    roll = scalar.atan2(2 * (q0 * q1 + q2 * q3), 1 - 2 * (q1**2 + q2**2))
    pitch = scalar.asin(2 * (q0 * q2 - q3 * q1))
    yaw = scalar.atan2(2 * (q0 * q3 + q1 * q2), 1 - 2 * (q2**2 + q3**2))
    return ca.vertcat(roll, pitch, yaw)
