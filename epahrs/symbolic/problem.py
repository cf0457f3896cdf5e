"""The per-sample problem of eq. 19 (paper eqs. 19-21) as the built-in model poses it,
and its hand-derived Gauss-Newton step.

Decision variable ``x = [q0, q1, q2, q3, a_x, a_y, a_z]``; given the prediction
``x̂``, the measurement ``y = [b_A; b_M/|b_M|]`` and the problem vector ``w``
(:data:`PROBLEM_NAMES`)::

    x̃ = argmin_x f(x; x̂, y, w)   s.t.   qᵀq = 1                  (eq. 19)

    f = ½ [ A ‖(C(q)(c a − g) − y_A)/|g|‖² + M ‖C(q) h − y_M‖² + H e_head(q)²
            + ‖q̂ − q‖² + P ‖(â − a)/|g|‖² ] / Σw

the paper's ``½ [μ ‖W (MS(x) − y)‖² + (1 − μ) ‖P (x̂ − x)‖²]`` divided by ``1 − μ``, the
weights made dimensionless (``docs/estimator.md``). ``c = 1`` is the paper's joint
estimate of tilt and acceleration; ``c = 0`` the acceleration apart: the tilt term does
not see it, and its prior holds it at its prediction, the accelerometer less gravity in
N at the propagated attitude. The model file
``epahrs/models/default.py`` declares these terms with the toolkit, which derives their
IPOPT reference and generic Gauss-Newton step; here is what it registers in place of
the generic step (:func:`closed_form_step`: :func:`gauss_newton_step`, a 3×3
positive-definite solve), and the embedded solver's loop and stopping rule
(:func:`iterate`) every model's solver runs. The tests keep the objective written out
by hand (``tests/reference/problem.py``) to hold both to it.
"""

from __future__ import annotations

import casadi as ca

import numpy as np

from .quaternion import normalize, product, psi, rotate_unit_to_body, to_matrix_unit
from .scalar import inverse_norm, unit_or_zero

#: The problem vector ``w`` of one sample, in order: the weights of eq. 19 at this
#: sample (``A``, ``M``, ``H``, ``P``; the attitude prior's weight is 1), the frame's
#: gravity and east axis, the unit reference field, how precisely to solve, and ``c``:
#: 1 where ``a`` is in the tilt term (the joint estimate), else 0. The update
#: makes it (from the time constants, ``Δt``, the start-up ramp and the sensor checks);
#: every solver of eq. 19 takes it as it is.
PROBLEM_NAMES = ("acc_weight", "mag_weight", "head_weight", "accel_prior", "g_x", "g_y", "g_z",
                 "east_x", "east_y", "east_z", "h_x", "h_y", "h_z", "solve_tol", "solve_max_iter", "joint")
PROBLEM_INDEX = {name: i for i, name in enumerate(PROBLEM_NAMES)}

def param(p, name):
    """Entry ``name`` of the problem vector ``p`` (:data:`PROBLEM_NAMES`)."""
    return p[PROBLEM_INDEX[name]]

def gravity_vector(p):
    return ca.vertcat(param(p, "g_x"), param(p, "g_y"), param(p, "g_z"))

def up_vector(p):
    """Unit up vector of N, ``−g/|g|``."""
    g = gravity_vector(p)
    return g * -inverse_norm(g)

def field_vector(p):
    return ca.vertcat(param(p, "h_x"), param(p, "h_y"), param(p, "h_z"))

def horizontal(v, up):
    """Component of ``v`` orthogonal to the unit vector ``up``."""
    return v - ca.dot(v, up) * up

def east_vector(p):
    return ca.vertcat(param(p, "east_x"), param(p, "east_y"), param(p, "east_z"))

def frame_constants(p):
    """``(u, e, 1/|g|²)`` of the problem vector: the up axis :func:`up_vector`, its east
    axis and ``1/|g|²`` (in C the update has them from its per-Δt kernel)."""
    g = gravity_vector(p)
    return up_vector(p), east_vector(p), 1 / ca.sumsqr(g)

def measured_north(q_hat, y_mag, p, up=None):
    """``n_B``: the unit magnetometer reading made horizontal with the predicted up
    (``up``: :func:`up_vector` of ``p`` when not given; ``q̂`` a unit quaternion); zero
    for a reading along the up axis (``scalar.unit_or_zero``: the heading term then pulls
    nowhere)."""
    return unit_or_zero(horizontal(y_mag, rotate_unit_to_body(q_hat, up_vector(p) if up is None else up)))


IPOPT_OPTIONS = {
    "ipopt.print_level": 0,
    "ipopt.sb": "yes",
    "print_time": False,
    "ipopt.tol": 1e-14,
    "ipopt.acceptable_tol": 1e-12,
    "ipopt.acceptable_iter": 0,
    "ipopt.mu_strategy": "adaptive",
}

def ldl_solve(A, b):
    """``A⁻¹ b`` for a symmetric positive-definite ``A`` by an unrolled ``LDLᵀ``
    factorisation: no square root, one division per pivot. The pivots are kept as
    ``−1/d``: CasADi turns a product by ``1/d`` back into a division at each use (in
    soft float a division costs about three multiplications), not one by ``−1/d``."""
    n = A.shape[0]
    L = [[None] * n for _ in range(n)]
    d, ninv = [None] * n, [None] * n
    for j in range(n):
        d[j] = A[j, j] - sum(L[j][k] ** 2 * d[k] for k in range(j))
        ninv[j] = -1 / d[j]
        for i in range(j + 1, n):
            L[i][j] = (sum(L[i][k] * L[j][k] * d[k] for k in range(j)) - A[i, j]) * ninv[j]
    z = []
    for i in range(n):
        z.append(b[i] - sum(L[i][k] * z[k] for k in range(i)))
    out = [None] * n
    for i in reversed(range(n)):
        out[i] = -(z[i] * ninv[i]) - sum(L[k][i] * out[k] for k in range(i + 1, n))
    return ca.vertcat(*out)


#: The per-sample constants of :func:`gauss_newton_step`, in order (see
#: :func:`step_constants`).
STEP_CONSTANTS = ("beta", "c_mag", "c_head", "c*c_acc/alpha", "c_pa/alpha", "east_x", "east_y", "east_z",
                  "north_bx", "north_by", "north_bz")

def step_constants(xhat, y, p, frame=None):
    """``k``: what :func:`gauss_newton_step` needs that no step changes, computed once
    per sample (in C by the measurement kernel, ``epahrs_kernel_measure``): with
    ``c_A = A/|g|²``, ``c_a = P/|g|²`` and ``α = c c_A + c_a``, the coefficients
    ``β = c_A c_a / α``, ``c_M = M``, ``c_H = H``, ``c c_A / α``, ``c_a / α``; the east axis ``e = n × u`` of
    N; the measured north ``n_B`` (:func:`measured_north`). ``frame``:
    :func:`frame_constants`, computed from ``p`` when not given (the C update has them
    from its per-Δt kernel)."""
    up, east, inv_g2 = frame_constants(p) if frame is None else frame
    # c c_A/α = c A / (c A + P) (|g|² cancels), c_a/α = 1 − c c_A/α and
    # β = c_A c_a/α: one division for the three.
    acc, prior, c = param(p, "acc_weight"), param(p, "accel_prior"), param(p, "joint")
    acc_alpha = c * acc / (c * acc + prior)
    return ca.vertcat(acc * inv_g2 * (1 - acc_alpha), param(p, "mag_weight"), param(p, "head_weight"),
                      acc_alpha, 1 - acc_alpha, east, measured_north(xhat[0:4], y[3:6], p, up))

def gauss_newton_step(x, xhat, y, p, k=None):
    """One Gauss-Newton step of eq. 19 on the quaternion manifold, in closed form.

    ``q⁺ = [1, ½δ] ⊗ q`` (renormalised), ``a⁺ = a + δa``, with ``[δ; δa]`` the
    Gauss-Newton step ``−(JᵀJ)⁻¹ Jᵀ r`` of :func:`residuals` (``J`` at ``δ = 0``), written
    in the navigation frame N (docs/estimator.md, "Solvers"): the body-frame residuals and their
    linearisation rotated by ``R = C(q)ᵀ``, which changes neither the norm nor the step,
    and ``q ⊗ [1, ½ C δ] = [1, ½δ] ⊗ q``, the same update as the body-frame step. In N
    the references stay as they are and only the three body-frame vectors are rotated,
    ``v_A = R y_A``, ``v_M = R y_M``, ``v_N = R n_B``. With ``r = c a − g``, the linearised
    residuals are ``r − v_A + r × δ + c δa`` (accelerometer), ``h − v_M + h × δ``
    (magnetometer), ``⟨e, v_N⟩ + u·δ`` (heading) and ``q̂ − q − ½ Ψ(q) δ`` (prior, with
    ``[0, δ] ⊗ q = Ψ(q) δ``, ``Ψ(q)ᵀΨ(q) = I``); the acceleration block of ``JᵀJ`` is
    ``α I``, so ``δa`` is eliminated (a Schur complement) and ``δ`` solves a 3×3
    positive-definite system (:func:`ldl_solve`)::

        S δ = −(β r × (v_A − c (â − a)) + c_M h × v_M + c_H r_H u − ½ Ψ(q)ᵀ (q̂ − q))
        S = β (|r|² I − r rᵀ) + c_M (|h|² I − h hᵀ) + c_H u uᵀ + ¼ I
        δa = c_a (â − a) / α − c c_A (r − v_A + r × δ) / α

    with the coefficients of :func:`step_constants` (``k``, computed from ``x̂``, ``y``
    and ``p`` when not given), ``r_H = ⟨e, v_N⟩`` the heading residual and
    ``u = v_N × e`` its gradient (``c`` 0 or 1: ``c² = c``). For ``c = 0`` the tilt step
    does not see ``a`` (``β = c_A``) and ``a⁺ = â``. Returns ``(x⁺, |δ|²)``; a test
    checks the step against automatic differentiation.
    """
    if k is None:
        k = step_constants(xhat, y, p)
    q, a = x[0:4], x[4:7]
    beta, c_mag, c_head, c_acc_alpha, c_pa_alpha = (k[i] for i in range(5))
    R = to_matrix_unit(q)
    v_acc, v_mag, v_north = R @ y[0:3], R @ y[3:6], R @ k[8:11]
    c = param(p, "joint")
    r, h, east = c * a - gravity_vector(p), field_vector(p), k[5:8]
    u = ca.cross(v_north, east)
    # The weighted vectors once, then every product of S and of the gradient from them.
    br, ch, cu = beta * r, c_mag * h, c_head * u
    S = ca.SX(3, 3)
    for i in range(3):
        j, l = (i + 1) % 3, (i + 2) % 3
        S[i, i] = br[j] * r[j] + br[l] * r[l] + ch[j] * h[j] + ch[l] * h[l] + cu[i] * u[i] + 0.25
        for j in range(i):
            S[i, j] = S[j, i] = cu[i] * u[j] - br[i] * r[j] - ch[i] * h[j]
    # The prior's differences are exactly zero at the first step (a soft-float
    # product by zero is short).
    da_prior, dq_prior = xhat[4:7] - a, xhat[0:4] - q
    grad = (ca.cross(br, v_acc - c * da_prior) + ca.cross(ch, v_mag) + ca.dot(east, v_north) * cu
            - 0.5 * (psi(q).T @ dq_prior))
    d = ldl_solve(S, -grad)
    da = c_pa_alpha * da_prior - c_acc_alpha * (r - v_acc + ca.cross(r, d))
    return ca.vertcat(normalize(product(ca.vertcat(1, 0.5 * d), q)), a + da), ca.sumsqr(d)

def closed_form_step(x, xhat, y_acc, y_mag, acc_weight, mag_weight, head_weight, accel_prior, joint, g, east, up, h):
    """:func:`gauss_newton_step` from its terms' parts, as a model registers it
    (``epahrs/models/default.py``): the state ``x = [q, a]`` and its prediction, the
    accelerometer and the unit magnetometer reading, the weights ``A``, ``M``, ``H``,
    ``P``, ``c`` (1: ``a`` in the tilt term), gravity, the east and up axes of N and the
    unit field ``h``."""
    w = ca.vertcat(acc_weight, mag_weight, head_weight, accel_prior, g, east, h, 0, 0, joint)
    y = ca.vertcat(y_acc, y_mag)
    return gauss_newton_step(x, xhat, y, w, step_constants(xhat, y, w, (up, east, 1 / ca.sumsqr(g))))

#: ``|δ₀|²`` of the stopping rule: the first step is rated as if it followed one of
#: ¼ rad, so alone it leaves an estimated ``4 |δ₁|²`` (measured: README).
FIRST_STEP_PRIOR2 = 1.0 / 16

def iterate(step, x0, tol, max_iter, min_iter=1):
    """The embedded solver's loop, as the generated C runs it: ``x, |δ|² = step(x)``
    from ``x0`` until the estimated error left, ``ρ |δ_k|``, is below ``tol``, at most
    ``max_iter`` steps. ``ρ`` is the largest step ratio ``|δ_j| / |δ_{j−1}|`` seen so far
    (``|δ₀|²`` = :data:`FIRST_STEP_PRIOR2`): for a linearly converging iteration it is
    the rate, so ``ρ |δ_k|`` is the error left, and the largest one guards against rates
    that alternate between the tilt and the heading; near the prediction (one short
    step) it is ``4 |δ₁|``, the quadratic regime. In squares: stop when
    ``|δ_k|² · ρ² < tol²``, and not before ``min_iter`` steps (a model's default 2:
    the rate measured, as a robust loss or a strongly nonlinear residual needs; 1 for the
    built-in, whose step near the prediction is quadratic,
    ``toolkit.derive.Built.min_iterations``). Returns ``(x̃, iterations)``."""
    tol2 = float(tol) ** 2
    x = np.asarray(x0, dtype=float).ravel()
    inv_prev2, rate2 = 1 / FIRST_STEP_PRIOR2, 0.0
    for it in range(1, int(max_iter) + 1):
        x_next, step2 = step(x)
        x, step2 = np.array(x_next).ravel(), float(step2)
        rate2 = max(rate2, step2 * inv_prev2)
        if it >= min_iter and step2 * rate2 < tol2:
            break
        # As epahrs.c: a division only when another step follows (IEEE: 1/0 = inf).
        inv_prev2 = 1 / step2 if step2 else np.inf
    return x, it
