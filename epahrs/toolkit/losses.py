"""Robust losses of a residual term: ``ρ(s)`` of the squared residual ``s = ‖r‖²``.

A term of a model costs ``w · ρ(‖r‖²)`` (``docs/toolkit.md``): the weight ``w`` carries
the sample rate (a time constant and ``Δt``), the loss acts on the residual in its own
units, so a Huber threshold means the same at 50 Hz and at 400 Hz. Gauss-Newton handles
a loss by iteratively reweighted least squares: each step weighs the term by
``w · ρ'(s)`` at the current iterate, whose fixed point is a stationary point of
``Σ w ρ(s)`` (the IPOPT reference minimises that sum directly).
"""

from __future__ import annotations

import casadi as ca


class Loss:
    """A loss given by its ``rho(s)``, a function of a CasADi scalar (the user's own
    ``ρ``: increasing, ``ρ(0) = 0``, ``ρ'(0) = 1`` for a residual near zero to cost as
    in least squares). ``ρ'`` comes from automatic differentiation."""

    quadratic = False

    def __init__(self, rho, name="loss"):
        if not callable(rho):
            raise ValueError(f"a loss needs a callable rho(s), got {rho!r}")
        self._rho, self.name = rho, name

    def rho(self, s):
        return self._rho(s)

    def weight(self, s):
        """``ρ'(s)``, the IRLS weight (by AD unless a subclass gives it)."""
        x = ca.SX.sym("s")
        return ca.substitute(ca.jacobian(self.rho(x), x), x, s)

    def __repr__(self):
        return f"{type(self).__name__}({self.name})"


class Quadratic(Loss):
    """``ρ(s) = s``: least squares."""

    quadratic = True

    def __init__(self):
        super().__init__(lambda s: s, "quadratic")

    def weight(self, s):
        return 1


class Huber(Loss):
    """``ρ(s) = s`` for ``s ≤ δ²``, ``2δ√s − δ²`` beyond: quadratic near zero, linear
    in ``|r|`` beyond ``δ`` (``δ`` in the residual's units; a number or a parameter)."""

    def __init__(self, delta):
        super().__init__(self._huber, "huber")
        self.delta = delta

    def _huber(self, s):
        d = self.delta
        return ca.if_else(s <= d * d, s, 2 * d * ca.sqrt(s) - d * d)

    def weight(self, s):
        d = self.delta
        return ca.if_else(s <= d * d, 1, d / ca.sqrt(s))


class Cauchy(Loss):
    """``ρ(s) = δ² log(1 + s/δ²)``: redescending, a residual far beyond ``δ`` has
    almost no pull (``ρ'(s) = 1/(1 + s/δ²)``)."""

    def __init__(self, delta):
        super().__init__(self._cauchy, "cauchy")
        self.delta = delta

    def _cauchy(self, s):
        d2 = self.delta * self.delta
        return d2 * ca.log1p(s / d2)

    def weight(self, s):
        return 1 / (1 + s / (self.delta * self.delta))
