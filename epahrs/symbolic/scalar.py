"""Scalar helpers built from +, −, ×, ÷ and comparisons only.

The generated C must need nothing from libm but ``sqrt`` (DESIGN §3, code
generation): these replace ``exp``, ``fmin`` and ``fmax`` inside the estimator so
the same expressions run in Python, under IPOPT and in C.
"""

from __future__ import annotations

import casadi as ca

_EXP_SQUARINGS = 4  # e^x = (e^(x/16))^16
_EXP_MAX_ARG = 50.0  # e^(−x) for x > 50 is below 2e-22: treated as e^(−50)


def smin(a, b):
    return ca.if_else(a < b, a, b)


def smax(a, b):
    return ca.if_else(a > b, a, b)


def clamp(x, lo, hi):
    return smin(smax(x, lo), hi)


def exp_neg(x):
    """``e^(−x)`` for ``x ≥ 0``, as ``1 / T₈(x/16)¹⁶`` with the degree-8 Taylor
    polynomial ``T₈`` of ``e^y``: relative error a few 1e-15 for ``x ≤ 1`` (decays over
    one sample), 2e-5 at ``x = 16``; always in (0, 1]."""
    y = clamp(x, 0, _EXP_MAX_ARG) / 2**_EXP_SQUARINGS
    t, term = 1, 1
    for k in range(1, 9):
        term = term * y / k
        t = t + term
    for _ in range(_EXP_SQUARINGS):
        t = t * t
    return 1 / t
