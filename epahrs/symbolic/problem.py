"""The per-sample estimation problem (paper eqs. 19-21, DESIGN §3) and its solvers.

Decision variable ``x = [q0, q1, q2, q3, a_x, a_y, a_z]``; given the prediction
``x̂`` and the measurement ``y = [b_A; b_M/|b_M|]``::

    x̃ = argmin_x f(x; x̂, y, p)   s.t.   qᵀq = 1                  (eq. 19)

with ``f`` documented in :mod:`epahrs.config`. Two solvers of the same problem:

- :func:`ipopt_solver`: IPOPT through ``casadi.nlpsol``, tight tolerance, started at
  ``x̂``: the reference.
- :func:`newton_function`: a fixed number of Newton iterations on the KKT system
  of the Lagrangian ``f + λ (qᵀq − 1)`` (the Hessian blocks of eqs. 20-21), started
  at ``x̂`` with the least-squares multiplier: a pure CasADi Function, exported to C.
"""

from __future__ import annotations

import functools

import casadi as ca

from ..config import PARAM_INDEX
from .quaternion import exp, normalize, product, rotate_to_body

NX = 7  #: size of the decision variable [q, a]
NY = 6  #: size of the measurement [b_A, b_M/|b_M|]
NP = len(PARAM_INDEX)  #: size of the runtime parameter vector
GN_ITERATIONS = 3  #: Gauss-Newton steps before the Newton-KKT steps (see newton_function)


def param(p, name):
    """Entry ``name`` of the runtime parameter vector ``p`` (see ``PARAM_NAMES``)."""
    return p[PARAM_INDEX[name]]


def gravity_vector(p):
    return ca.vertcat(param(p, "g_x"), param(p, "g_y"), param(p, "g_z"))


def up_vector(p):
    """Unit up vector of N, ``−g/|g|``."""
    g = gravity_vector(p)
    return -g / ca.norm_2(g)


def field_vector(p):
    return ca.vertcat(param(p, "h_x"), param(p, "h_y"), param(p, "h_z"))


def horizontal(v, up):
    """Component of ``v`` orthogonal to the unit vector ``up``."""
    return v - ca.dot(v, up) * up


def north_vector(p):
    return ca.vertcat(param(p, "north_x"), param(p, "north_y"), param(p, "north_z"))


def heading_residual(q, q_hat, y_mag, p):
    """Heading-only magnetometer residual (DESIGN §4a), ``sin`` of the heading error.

    ``⟨C(q) e_N, n_B⟩``: the estimated east axis in the body frame against the measured
    north ``n_B``, the magnetometer reading made horizontal with the *predicted* up
    ``C(q̂) u`` (a constant of the per-sample problem) and normalised. Zero when the
    estimate's east is orthogonal to the measured north. Its gradient in ``q`` points
    along the body's up axis, so it corrects heading and not tilt (a residual built
    from the estimate's own projection would pull the tilt too), and it ignores the
    field's dip and norm.
    """
    up = up_vector(p)
    east = ca.cross(north_vector(p), up)
    up_b = rotate_to_body(q_hat, up)
    n_b = horizontal(y_mag, up_b)
    return ca.dot(rotate_to_body(q, east), n_b / ca.norm_2(n_b))


def measurement_model(x, p):
    """``MS(x) = [C(q)(a − g); C(q) h_M]`` (eq. 19's predicted measurements)."""
    q, a = x[0:4], x[4:7]
    return ca.vertcat(rotate_to_body(q, a - gravity_vector(p)), rotate_to_body(q, field_vector(p)))


def residuals(x, xhat, y, p):
    """The stacked, weighted residual ``r`` with ``f = ½ ‖r‖² / scale`` (see
    :func:`objective`): measurement part times ``√μ``, prior part times ``√(1 − μ)``."""
    mu = param(p, "mu")
    g0 = ca.norm_2(gravity_vector(p))
    ms = measurement_model(x, p)
    fit = ca.vertcat(
        param(p, "w_acc") * (ms[0:3] - y[0:3]) / g0,
        param(p, "w_mag") * (ms[3:6] - y[3:6]),
        param(p, "w_head") * heading_residual(x[0:4], xhat[0:4], y[3:6], p),
    )
    prior = ca.vertcat(param(p, "p_q") * (xhat[0:4] - x[0:4]), param(p, "p_a") * (xhat[4:7] - x[4:7]) / g0)
    return ca.vertcat(ca.sqrt(mu) * fit, ca.sqrt(1 - mu) * prior)


def objective_scale(p):
    """``(1 − μ) p_q² + μ w_acc²``: makes the objective's Hessian of order one."""
    mu = param(p, "mu")
    return (1 - mu) * param(p, "p_q") ** 2 + mu * param(p, "w_acc") ** 2


def objective(x, xhat, y, p):
    """Objective ``f`` of eq. 19 with dimensionless residuals (see ``config``):
    ``½ ‖residuals‖²``, divided by :func:`objective_scale` so its Hessian is of order
    one whatever the ratios (the minimiser is unchanged, IPOPT's tolerances stay
    meaningful)."""
    return 0.5 * ca.sumsqr(residuals(x, xhat, y, p)) / objective_scale(p)


def constraint(x):
    """Unit-norm constraint ``qᵀq − 1 = 0``."""
    return ca.sumsqr(x[0:4]) - 1


def _symbols():
    return ca.SX.sym("x", NX), ca.SX.sym("xhat", NX), ca.SX.sym("y", NY), ca.SX.sym("p", NP)


@functools.lru_cache(maxsize=None)
def problem_functions():
    """CasADi Functions of the problem: ``f``, ``∇ₓL``, ``c``; for checks and tests."""
    x, xhat, y, p = _symbols()
    lam = ca.SX.sym("lam")
    f = objective(x, xhat, y, p)
    grad_l = ca.gradient(f + lam * constraint(x), x)
    return {
        "f": ca.Function("f", [x, xhat, y, p], [f]),
        "grad_lagrangian": ca.Function("grad_l", [x, lam, xhat, y, p], [grad_l]),
        "c": ca.Function("c", [x], [constraint(x)]),
    }


IPOPT_OPTIONS = {
    "ipopt.print_level": 0,
    "ipopt.sb": "yes",
    "print_time": False,
    "ipopt.tol": 1e-14,
    "ipopt.acceptable_tol": 1e-12,
    "ipopt.acceptable_iter": 0,
    "ipopt.mu_strategy": "adaptive",
}


def ipopt_solver(objective_fn=objective):
    """The reference solver: ``nlpsol`` with parameters ``[x̂; y; p]``, for the
    project's objective or any other ``objective_fn(x, x̂, y, p)``.

    Call it with ``x0=x̂, p=ca.vertcat(x̂, y, p), lbg=0, ubg=0``.
    """
    x, xhat, y, p = _symbols()
    nlp = {"x": x, "p": ca.vertcat(xhat, y, p), "f": objective_fn(x, xhat, y, p), "g": constraint(x)}
    return ca.nlpsol("epahrs_ipopt", "ipopt", nlp, IPOPT_OPTIONS)


@functools.lru_cache(maxsize=None)
def gauss_newton_step():
    """One Gauss-Newton step on the quaternion manifold (DESIGN §3's alternative):
    ``q⁺ = q ⊗ exp(½ δ)``, ``a⁺ = a + δa`` with ``[δ; δa] = −(JᵀJ)⁻¹ Jᵀ r``, a 6×6
    positive-definite system. It keeps ``|q| = 1`` and is a descent step from far
    away, where a pure Newton-KKT step may not be."""
    x, xhat, y, p = _symbols()
    d = ca.SX.sym("d", 6)
    q_new = product(x[0:4], exp(0.5 * d[0:3]))
    r = residuals(ca.vertcat(q_new, x[4:7] + d[3:6]), xhat, y, p)
    J = ca.substitute(ca.jacobian(r, d), d, ca.SX.zeros(6))
    r0 = ca.substitute(r, d, ca.SX.zeros(6))
    step = -ca.solve(J.T @ J, J.T @ r0)
    x_new = ca.vertcat(normalize(product(x[0:4], exp(0.5 * step[0:3]))), x[4:7] + step[3:6])
    return ca.Function("epahrs_gn_step", [x, xhat, y, p], [x_new])


@functools.lru_cache(maxsize=None)
def newton_function(iterations, gn_iterations=GN_ITERATIONS):
    """``x̃ = newton(x̂, y, p)``: ``gn_iterations`` Gauss-Newton steps on the manifold
    from ``x̂``, then ``iterations`` unrolled Newton-KKT steps, all in one Function.

    Each Newton-KKT step solves ``[∇²L  ∇c; ∇cᵀ 0] [Δx; Δλ] = −[∇L; c]`` (the
    Hessian blocks of eqs. 20-21); the multiplier starts at its least-squares value
    ``λ = −(q·∇_q f)/(2 qᵀq)``. Gauss-Newton brings the iterate into Newton's basin
    when the measurement pulls far from the prediction; Newton reaches the exact
    optimum of eq. 19 (Gauss-Newton alone stops short of it where residuals remain).
    """
    return kkt_solver(objective, iterations, gn_iterations, "epahrs_newton")


def kkt_solver(objective_fn, iterations, gn_iterations=0, name="newton"):
    """``x̃ = solver(x̂, y, p)`` for any objective ``objective_fn(x, x̂, y, p)`` under
    ``qᵀq = 1``: ``gn_iterations`` Gauss-Newton steps (on :func:`residuals`, so only
    for the project's objective) then ``iterations`` Newton-KKT steps from ``x̂``."""
    kkt_step, lam0 = _kkt_functions(objective_fn)
    gn = gauss_newton_step()
    # An MX graph of calls to the SX steps: the generated C holds each step once.
    xhat, y, p = ca.MX.sym("xhat", NX), ca.MX.sym("y", NY), ca.MX.sym("p", NP)
    xs = xhat
    for _ in range(gn_iterations):
        xs = gn(xs, xhat, y, p)
    lams = lam0(xs, xhat, y, p)
    for _ in range(iterations):
        xs, lams = kkt_step(xs, lams, xhat, y, p)
    return ca.Function(name, [xhat, y, p], [xs], ["xhat", "y", "p"], ["x"])


@functools.lru_cache(maxsize=None)
def _kkt_functions(objective_fn):
    """The Newton-KKT step and the least-squares multiplier, as SX Functions."""
    x, xhat, y, p = _symbols()
    lam = ca.SX.sym("lam")
    f = objective_fn(x, xhat, y, p)
    c = constraint(x)
    grad_f = ca.gradient(f, x)
    grad_c = ca.gradient(c, x)
    grad_l = grad_f + lam * grad_c
    hess_l = ca.hessian(f + lam * c, x)[0]
    kkt = ca.blockcat([[hess_l, grad_c], [grad_c.T, ca.SX.zeros(1, 1)]])
    dz = -ca.solve(kkt, ca.vertcat(grad_l, c))
    kkt_step = ca.Function("epahrs_kkt_step", [x, lam, xhat, y, p], [x + dz[0:NX], lam + dz[NX]])
    lam0 = ca.Function("epahrs_lambda0", [x, xhat, y, p], [-ca.dot(x[0:4], grad_f[0:4]) / (2 * ca.sumsqr(x[0:4]))])
    return kkt_step, lam0
