"""The tests' reference formulation of eq. 19 (the per-sample problem of
``epahrs.symbolic.problem``), written out by hand: its objective and constraint, the
IPOPT solver of it, and the embedded solver's loop over the closed-form step, as
Functions of the problem vector. The model file ``epahrs/models/default.py`` is held
to these by the tests."""

from __future__ import annotations

import functools

import casadi as ca
import numpy as np

from epahrs.symbolic.problem import (IPOPT_OPTIONS, PROBLEM_NAMES, STEP_CONSTANTS, field_vector, frame_constants, gauss_newton_step,
                                     gravity_vector, iterate, measured_north, param, step_constants)
from epahrs.symbolic.quaternion import rotate_to_body
from epahrs.symbolic.scalar import inverse_norm

NX = 7  #: size of the decision variable [q, a]
NY = 6  #: size of the measurement [b_A, b_M/|b_M|]
NW = len(PROBLEM_NAMES)  #: size of the problem vector
NK = len(STEP_CONSTANTS)  #: size of the step constants


def frame_axes(g, north):
    """``(u, e, 1/|g|²)``: the up axis ``u = −g/|g|``, the east axis ``e = n × u`` of N
    and ``1/|g|²``, from the frame alone (the C update keeps them, see
    ``dynamics.constants``)."""
    up = g * -inverse_norm(g)
    return up, ca.cross(north, up), 1 / ca.sumsqr(g)

def heading_residual(q, q_hat, y_mag, p):
    """Heading-only magnetometer residual (docs/estimator.md), ``sin`` of the heading error.

    ``⟨C(q) e_N, n_B⟩``: the estimated east axis in the body frame against the measured
    north ``n_B``, the magnetometer reading made horizontal with the *predicted* up
    ``C(q̂) u`` (a constant of the per-sample problem) and normalised. Zero when the
    estimate's east is orthogonal to the measured north. Its gradient in ``q`` points
    along the body's up axis, so it corrects heading and not tilt (a residual built
    from the estimate's own projection would pull the tilt too), and it ignores the
    field's dip and norm.
    """
    _, east, _ = frame_constants(p)
    return ca.dot(rotate_to_body(q, east), measured_north(q_hat, y_mag, p))

def measurement_model(x, p):
    """``MS(x) = [C(q)(c a − g); C(q) h_M]`` (eq. 19's predicted measurements; ``c`` 1
    for the joint estimate of tilt and acceleration, the paper's, else 0)."""
    q, a = x[0:4], x[4:7]
    return ca.vertcat(rotate_to_body(q, param(p, "joint") * a - gravity_vector(p)), rotate_to_body(q, field_vector(p)))

def terms(x, xhat, y, p):
    """The terms of eq. 19 as ``(weight, residual)`` pairs: accelerometer, full
    magnetometer, heading-only magnetometer, attitude prior, acceleration prior."""
    g0 = ca.norm_2(gravity_vector(p))
    ms = measurement_model(x, p)
    return [
        (param(p, "acc_weight"), (ms[0:3] - y[0:3]) / g0),
        (param(p, "mag_weight"), ms[3:6] - y[3:6]),
        (param(p, "head_weight"), heading_residual(x[0:4], xhat[0:4], y[3:6], p)),
        (1, xhat[0:4] - x[0:4]),
        (param(p, "accel_prior"), (xhat[4:7] - x[4:7]) / g0),
    ]

def residuals(x, xhat, y, p):
    """The stacked residual ``r`` of Gauss-Newton, ``f = ½ ‖r‖² / scale`` (see
    :func:`objective`): each term times the square root of its weight."""
    return ca.vertcat(*[ca.sqrt(w) * r for w, r in terms(x, xhat, y, p)])

def objective_scale(p):
    """``1 + A``: makes the objective's Hessian of order one."""
    return 1 + param(p, "acc_weight")

def objective(x, xhat, y, p):
    """Objective ``f`` of eq. 19 with dimensionless residuals (see ``config``):
    ``½ ‖residuals‖²``, divided by :func:`objective_scale` so its Hessian is of order
    one whatever the ratios (the minimiser is unchanged, IPOPT's tolerances stay
    meaningful)."""
    return 0.5 * sum(w * ca.sumsqr(r) for w, r in terms(x, xhat, y, p)) / objective_scale(p)

def constraint(x):
    """Unit-norm constraint ``qᵀq − 1 = 0``."""
    return ca.sumsqr(x[0:4]) - 1

def _symbols():
    return ca.SX.sym("x", NX), ca.SX.sym("xhat", NX), ca.SX.sym("y", NY), ca.SX.sym("w", NW)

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

def ipopt_solver(objective_fn=objective):
    """The reference solver: ``nlpsol`` with parameters ``[x̂; y; p]``, for the
    project's objective or any other ``objective_fn(x, x̂, y, p)``.

    Call it with ``x0=x̂, p=ca.vertcat(x̂, y, p), lbg=0, ubg=0``.
    """
    x, xhat, y, p = _symbols()
    nlp = {"x": x, "p": ca.vertcat(xhat, y, p), "f": objective_fn(x, xhat, y, p), "g": constraint(x)}
    return ca.nlpsol("epahrs_ipopt", "ipopt", nlp, IPOPT_OPTIONS)

@functools.lru_cache(maxsize=None)
def step_constants_function():
    """``k = step_constants(x̂, y, w)`` as a Function (the Python solver's; in C the
    measurement kernel writes ``k``)."""
    _, xhat, y, p = _symbols()
    return ca.Function("epahrs_step_constants", [xhat, y, p], [step_constants(xhat, y, p)],
                       ["xhat", "y", "w"], ["k"], {"cse": True})

@functools.lru_cache(maxsize=None)
def solve_step_function():
    """``(x⁺, |δ|²) = step(x, x̂, y, k, w)``: :func:`gauss_newton_step` as the kernel the
    embedded solver loops over (in C: ``epahrs_kernel_solve_step``)."""
    x, xhat, y, p = _symbols()
    k = ca.SX.sym("k", NK)
    return ca.Function("epahrs_kernel_solve_step", [x, xhat, y, k, p], list(gauss_newton_step(x, xhat, y, p, k)),
                       ["x", "xhat", "y", "k", "w"], ["x_next", "step2"], {"cse": True})

def embedded_solve(xhat, y, p, k=None):
    """The embedded solver of eq. 19, as the generated C runs it: Gauss-Newton steps
    (:func:`solve_step_function`) from ``x̂`` by the stopping rule of :func:`iterate`,
    ``solve_tol`` and ``solve_max_iter`` from ``p``. ``k``: the step's constants
    (:func:`step_constants`; computed here when not given). Returns ``(x̃, iterations)``."""
    step = solve_step_function()
    p = np.asarray(p, dtype=float).ravel()
    if k is None:
        k = step_constants_function()(xhat, y, p)
    return iterate(lambda x: step(x, xhat, y, k, p), xhat, param(p, "solve_tol"), param(p, "solve_max_iter"))
