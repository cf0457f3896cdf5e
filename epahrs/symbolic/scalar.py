"""Scalar helpers built from +, −, ×, ÷ and comparisons only.

The generated C must need nothing from libm but ``sqrt`` (docs/generated-c.md, code
generation): these replace ``exp`` and ``atan2`` inside the estimator so the same
expressions run in Python, under IPOPT and in C; ``fmin`` and ``fmax`` become
ternaries in the C (``codegen.kernels``).
"""

from __future__ import annotations

import math

import casadi as ca

_EXP_SQUARINGS = 4  # e^x = (e^(x/16))^16
_EXPM1_SQUARINGS = 6  # e^x − 1 from e^(x/64) − 1
_EXP_MAX_ARG = 50.0  # e^(−x) for x > 50 is below 2e-22: treated as e^(−50)


def inverse_norm(v):
    """``1/|v|`` to multiply by, once for several uses. CasADi's simplifier turns
    ``v * (1/x)`` back into ``v / x``, a division at each use (in soft float a
    division costs about three multiplications); written ``√(1/vᵀv)`` it stays one
    division and one square root, then a multiplication per use."""
    return ca.sqrt(1 / ca.sumsqr(v))


def unit_or_zero(v):
    """``v/|v|``, and zero (not NaN) for a zero ``v``: ``|v|²`` is floored at 1e-30 (a
    float's smallest normal is 1.2e-38), which leaves every other vector as it was."""
    return v * ca.sqrt(1 / ca.fmax(ca.sumsqr(v), 1e-30))


def smin(a, b):
    """``min(a, b)``: CasADi's ``fmin``, which the generated C writes as a ternary
    (``kernels``: one comparison; an ``if_else`` is a comparison, its result as a
    number tested three times and an addition, a dozen soft-float calls)."""
    return ca.fmin(a, b)


def smax(a, b):
    """``max(a, b)``, as :func:`smin`."""
    return ca.fmax(a, b)


def clamp(x, lo, hi):
    return smin(smax(x, lo), hi)


def exp_neg(x):
    """``e^(−x)`` for ``x ≥ 0``, as ``1 / T₈(x/16)¹⁶`` with the degree-8 Taylor
    polynomial ``T₈`` of ``e^y``: relative error a few 1e-15 for ``x ≤ 1`` (decays over
    one sample), 2e-5 at ``x = 16``; always in (0, 1]."""
    y = clamp(x, 0, _EXP_MAX_ARG) * (1.0 / 2**_EXP_SQUARINGS)
    t = 1.0 / math.factorial(8)
    for k in range(7, -1, -1):  # Horner on the coefficients 1/k!
        t = 1.0 / math.factorial(k) + y * t
    for _ in range(_EXP_SQUARINGS):
        t = t * t
    return 1 / t


def expm1(x):
    """``e^x − 1`` for ``x ≥ 0`` (clamped to [0, 50]) without the cancellation of
    ``e^x − 1`` at small ``x``: ``t = e^y − 1`` at ``y = x/64`` by its degree-8 Taylor
    polynomial (no constant term), then squarings ``(1 + t)² − 1 = t (2 + t)``.
    Six squarings: relative error about 1e-16 for ``x ≤ 1``, below 1e-9 up to ``x = 20``."""
    y = clamp(x, 0, _EXP_MAX_ARG) * (1.0 / 2**_EXPM1_SQUARINGS)
    t = 1.0 / math.factorial(8)
    for k in range(7, 0, -1):  # Horner on 1/k!, the constant term left out
        t = 1.0 / math.factorial(k) + y * t
    t = y * t
    for _ in range(_EXPM1_SQUARINGS):
        t = t * (2 + t)
    return t


def _atan_unit(t):
    """``atan(t)`` for ``|t| ≤ 1``: two half-angle reductions
    ``atan(t) = 2 atan(t / (1 + √(1 + t²)))`` bring ``|t|`` below tan(π/16) ≈ 0.2,
    then the odd series to t²¹ (truncation below 1e-17)."""
    for _ in range(2):
        t = t / (1 + ca.sqrt(1 + t * t))
    t2 = t * t
    series, power = 0, t
    for k in range(11):
        series = series + (-1) ** k * power / (2 * k + 1)
        power = power * t2
    return 4 * series


def atan2(y, x):
    """``atan2(y, x)`` in (−π, π] from ``sqrt`` and arithmetic only.

    For ``x ≥ 0``: ``2 atan(y / (r + x))`` with ``r = √(x² + y²)`` (the argument is in
    [−1, 1]); for ``x < 0``: ``±π − atan2(y, −x)``. ``atan2(0, 0) = 0``.
    """
    r = ca.sqrt(x * x + y * y)

    def right_half(yy, xx):  # xx ≥ 0
        return 2 * _atan_unit(yy / smax(r + xx, 1e-30))

    return ca.if_else(
        x >= 0,
        right_half(y, x),
        ca.if_else(y >= 0, ca.pi, -ca.pi) - right_half(y, -x),
    )


def asin(s):
    """``asin(s)`` for ``s`` in [−1, 1] (clamped), as ``atan2(s, √(1 − s²))``."""
    s = clamp(s, -1, 1)
    return atan2(s, ca.sqrt(1 - s * s))


#: ``Δt/τ`` beyond which a correction is whole: its weight stops at ``(e^16 − 1)/4``
#: (2.2e6, a per-sample gain of 1 − 1e-7), so the per-sample problem stays well
#: conditioned when ``Δt`` is far longer than ``τ``.
MAX_STEPS_PER_TAU = 16.0


def time_weight(dt, tau):
    """The per-sample weight of a correction with time constant ``τ`` (the attitude
    prior's weight 1): ``(e^(Δt/τ) − 1)/4``. For a small error the solve of eq. 19 then
    keeps ``¼/(W + ¼) = e^(−Δt/τ)`` of it per sample, ``e^(−t/τ)`` after ``t`` seconds at
    any rate; ``τ = inf`` gives 0 (no correction); ``Δt/τ`` is capped at
    :data:`MAX_STEPS_PER_TAU`."""
    return 0.25 * expm1(smin(dt / tau, MAX_STEPS_PER_TAU))


def within_range(v, full_scale):
    """Every component of ``v`` strictly inside ``±full_scale`` (a sensor at its full
    scale is saturated): the largest ``|v_i|`` below it. ``|x|`` is a sign-bit operation
    in C (no library call in soft float, unlike a product) and the largest of three two
    comparisons (``scalar.smax``), where a logical *and* of three tests would carry
    each result through the library as a number."""
    return smax(smax(ca.fabs(v[0]), ca.fabs(v[1])), ca.fabs(v[2])) < full_scale
