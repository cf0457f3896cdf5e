"""Online hard-iron calibration of the magnetometer: a sphere fit by forgetting moments
(DESIGN §13), declared as a model's signals (``docs/estimator.md``, "The magnetometer's
offset"; the built-in model uses it, a model of your own can).

>>> cal = hard_iron(m, on=p["mag_cal"], tau=p["mag_cal_tau"], tol=0.1, norm=mag_norm.prev)  # doctest: +SKIP
>>> cal.feed(turning)                                                                     # doctest: +SKIP
>>> reading = m.mag - cal.offset.now                                                      # doctest: +SKIP

The reading is ``m = C(q)ᵀ h B + o + n``. While the sensor turns ``|m − o|² = B²``,
linear in ``θ = [o; B² − oᵀo]``; its least-squares solution over the samples seen is
``Σ o = ½ d`` with ``Σ = Cov(m)``, ``d = Cov(m, |m|²)``. The fit keeps those moments,
exponentially forgotten with the time constant ``tau`` of turning (Welford's update,
stable in float; a cumulative mean until ``tau`` of turning has been seen, so the first
seconds count fully):

    δ = m − μ,  μ ← μ + α δ,  Σ ← (1 − α)(Σ + α δδᵀ),
    δ_y = |m|² − ν,  ν ← ν + α δ_y,  d ← (1 − α)(d + α δ δ_y),
    α = max(1 − e^(−Δt/τ), Δt/T),  T the time fed so far.

The fit is ridge-regularised toward the offset in use, ``o* = o + (Σ + εI)⁻¹ (½ d −
Σ o)`` (by the adjugate, ``ε = ridge · B_ref²``): a direction the readings do not span
(the axis of a turn about one axis) stays where it was. ``B*² = ν − 2μᵀo* + o*ᵀo*``.
The excitation is read from ``Σ``'s invariants against the reference norm ``B_ref``:
``tr adj Σ / tr Σ``, within [λ₂/3, 2λ₂] of its middle eigenvalue (an arc of a circle),
and ``det Σ / tr adj Σ``, within [λ₃/3, λ₃] of its smallest (the sphere). The offset in
use moves to the fit (a ``jump``) when the reading agrees with it (``| |m − o*|² − B*² |
< 2 tol B*²``) and either the directions span an arc and the fit is more than
``realign · B*`` away (``large``: the model re-learns its references and re-aligns its
heading) or they span the sphere and it is more than ``step · B*`` away. The moments are
fed only while the sensor turns, so at rest the fit holds, and once the offset has
moved only by readings that agree with the fit, so a disturbance of the norm does not
move it."""

import casadi as ca

from ..symbolic.scalar import smax
from .model import decay

#: A floor for divisions by a determinant that is zero until the sensor has turned.
TINY = 1e-30


def _symmetric(v):
    """The 3×3 symmetric matrix of its upper triangle ``(xx, xy, xz, yy, yz, zz)``."""
    return ca.vertcat(ca.horzcat(v[0], v[1], v[2]), ca.horzcat(v[1], v[3], v[4]), ca.horzcat(v[2], v[4], v[5]))


def _upper(M):
    return ca.vertcat(M[0, 0], M[0, 1], M[0, 2], M[1, 1], M[1, 2], M[2, 2])


def sphere_fit(mu, cov, nu, d, offset, ridge):
    """The fit of the moments, ridge-regularised toward ``offset``: ``o* = o + (Σ +
    ridge·I)⁻¹ (½ d − Σ o)`` (by the adjugate), its squared norm ``B*² = ν − 2μᵀo* +
    o*ᵀo*``, and ``tr adj Σ``, ``det Σ`` of the moments themselves (from those of ``Σ +
    ridge·I``: ``tr adj`` less ``ε(2 tr Σ + 3ε)``, ``det`` less ``ε(tr adj Σ + ε(tr Σ +
    ε))``). ``cov``: the upper triangle of ``Σ``."""
    c = cov + ridge * ca.DM([1, 0, 0, 1, 0, 1])
    adj = ca.vertcat(c[3] * c[5] - c[4] * c[4], c[2] * c[4] - c[1] * c[5], c[1] * c[4] - c[2] * c[3],
                     c[0] * c[5] - c[2] * c[2], c[1] * c[2] - c[0] * c[4], c[0] * c[3] - c[1] * c[1])
    det = c[0] * adj[0] + c[1] * adj[1] + c[2] * adj[2]
    fit = offset + ca.mtimes(_symmetric(adj), 0.5 * d - ca.mtimes(_symmetric(cov), offset)) / smax(det, TINY)
    trace = cov[0] + cov[3] + cov[5]
    minors = adj[0] + adj[3] + adj[5] - ridge * (2 * trace + 3 * ridge)
    return fit, nu - 2 * ca.dot(mu, fit) + ca.sumsqr(fit), trace, minors, det - ridge * (minors + ridge * (trace + ridge))


class HardIron:
    """The fit's signals on a model and what the model reads of them (:func:`hard_iron`):
    ``offset`` (the signal of the offset in use, body frame, the magnetometer's unit;
    columns ``off_x..z``), ``jump`` (the offset moves at this sample), ``large`` (by more
    than ``realign`` of the norm: the model re-aligns its heading), ``fit`` and ``b2``
    (the fit and its squared norm, from the moments before this sample), ``in_use``
    (the offset at this sample: ``offset``'s rule, an expression of the values before
    this sample, so that the rules of signals declared before ``offset`` may read it)."""

    def __init__(self, model, on, tau, tol, norm, step, excitation, ridge, realign, name):
        m = self.model = model
        self.fed_t = m.signal(f"{name}_fit_t", doc="time the sphere fit has been fed (turning)", unit="s")
        self.mu = m.signal(f"{name}_fit_mu", 3, doc="sphere fit: mean reading")
        self.cov = m.signal(f"{name}_fit_cov", 6, doc="sphere fit: covariance of the readings (xx, xy, xz, yy, yz, zz)")
        self.nu = m.signal(f"{name}_fit_nu", doc="sphere fit: mean squared norm of the readings")
        self.d = m.signal(f"{name}_fit_d", 3, doc="sphere fit: covariance of the readings with their squared norm")
        offset = self.offset = m.signal(f"{name}_offset", 3, columns=("off_x", "off_y", "off_z"),
                                        doc="hard-iron offset in use, body frame (the magnetometer's unit)")
        self.tau = tau
        level = norm * norm
        self.fit, b2, trace, minors, det = sphere_fit(self.mu.prev, self.cov.prev, self.nu.prev, self.d.prev,
                                                      offset.prev, ridge * level)
        self.b2 = b2
        plane = minors > excitation[0] * level * trace  # λ₂: an arc of a circle
        sphere = ca.logic_and(plane, det > excitation[1] * level * minors)  # λ₃: the sphere
        self.agrees = ca.fabs(ca.sumsqr(m.mag - self.fit) - b2) < 2 * tol * b2
        self.usable = ca.logic_and(on, m.mag_ok)
        moved = ca.sumsqr(self.fit - offset.prev)
        large = moved > realign ** 2 * b2
        self.jump = ca.logic_and(ca.logic_and(self.usable, self.agrees),
                                 ca.logic_or(ca.logic_and(plane, large), ca.logic_and(sphere, moved > step ** 2 * b2)))
        self.large = ca.logic_and(self.jump, large)
        self.in_use = ca.if_else(self.jump, self.fit, offset.prev)
        m.update(offset, self.in_use)

    def feed(self, turning):
        """The moments' rules: fed while ``turning`` and, once the offset has moved, only
        by readings that agree with the fit."""
        m = self.model
        trusted = ca.sumsqr(self.offset.prev) > 0  # the offset has moved once
        feed = ca.logic_and(ca.logic_and(self.usable, turning),
                            ca.logic_or(ca.logic_not(trusted), self.agrees))
        t_now = self.fed_t.prev + feed * m.dt
        m.update(self.fed_t, t_now)
        alpha = feed * smax(1 - decay(m.dt, self.tau), m.dt / smax(t_now, m.dt))
        mu, cov, nu, d = self.mu.prev, self.cov.prev, self.nu.prev, self.d.prev
        delta = m.mag - mu
        dy = ca.sumsqr(m.mag) - nu
        m.update(self.mu, mu + alpha * delta)
        m.update(self.cov, (1 - alpha) * (cov + alpha * _upper(ca.mtimes(delta, delta.T))))
        m.update(self.nu, nu + alpha * dy)
        m.update(self.d, (1 - alpha) * (d + alpha * dy * delta))


def hard_iron(model, on, tau, tol, norm, step=0.005, excitation=(0.02, 0.005), ridge=0.005, realign=0.15,
              name="mag"):
    """Declare the sphere fit of the magnetometer on ``model`` (:class:`HardIron`; then
    give when it is fed with :meth:`HardIron.feed`). ``on``: the fit runs (else the
    offset stays 0); ``tau``: its forgetting time constant of turning, s; ``tol``: the
    fraction of the norm a reading may differ from the fit's; ``norm``: the model's
    reference norm of the field, before this sample (a fit of a small arc has a small
    sphere: the excitation is taken against this norm); ``step``: the fraction of the
    norm the offset moves by at least once the directions span the sphere;
    ``excitation``: the middle and the smallest eigenvalue of the readings' covariance,
    over the squared norm, the fit needs to move the offset by more than ``realign``
    (an arc) and by ``step`` (the sphere); ``ridge``: over the squared norm, the ridge
    that keeps a direction the readings do not span where it was. The signals are
    named ``{name}_offset``, ``{name}_fit_t``, ``_mu``, ``_cov``, ``_nu``, ``_d``."""
    return HardIron(model, on, tau, tol, norm, step, excitation, ridge, realign, name)
