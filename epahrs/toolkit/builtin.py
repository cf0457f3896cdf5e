"""The built-in model's per-sample problem through the generic solver.

The built-in estimator solves eq. 19 (``symbolic.problem``) with a hand-derived step,
``problem.gauss_newton_step``: its registered specialisation (``"closed_form"``). The
same terms, ``problem.terms``, through the generic IRLS Gauss-Newton of
:mod:`epahrs.toolkit.solvers` give ``"generic"``, a kernel of the same named inputs and
outputs that the C library can take in its place (``epahrs generate --step generic``,
``epahrs perf --step generic``). A test holds the two equal to 1e-12.
"""

from __future__ import annotations

import functools

import casadi as ca

from ..symbolic import problem
from .losses import Quadratic
from .solvers import gauss_newton_step


@functools.lru_cache(maxsize=None)
def generic_step_function():
    """``(x⁺, |δ|²) = step(x, x̂, y, k, w)`` of eq. 19 by the generic solver (``k``, the
    closed form's constants, is not read)."""
    x, xhat, y, w = (ca.SX.sym(n, size) for n, size in (("x", problem.NX), ("xhat", problem.NX),
                                                          ("y", problem.NY), ("w", problem.NW)))
    k = ca.SX.sym("k", problem.NK)
    terms = [(weight, residual, Quadratic()) for weight, residual in problem.terms(x, xhat, y, w)]
    (q_next, a_next), step2 = gauss_newton_step([("quaternion", x[0:4]), ("vector", x[4:7])], terms)
    return ca.Function("epahrs_kernel_solve_step", [x, xhat, y, k, w], [ca.vertcat(q_next, a_next), step2],
                       ["x", "xhat", "y", "k", "w"], ["x_next", "step2"], {"cse": True})


#: The steps the built-in model's C can be generated with, by name.
STEPS = {"closed_form": problem.solve_step_function, "generic": generic_step_function}
