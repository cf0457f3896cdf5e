"""Online hard-iron calibration of the magnetometer: a sphere fit by forgetting moments,
used only where the physics agrees (DESIGN §13), declared as a model's signals
(``docs/estimator.md``, "The magnetometer's offset"; the built-in model uses it, a model
of your own can).

>>> cal = hard_iron(m, p["mag_cal"], p["mag_cal_tau"], 0.1, mag_norm.prev, mag_dip.prev, up,  # doctest: +SKIP
...                 p["mag_dip_tol"], p["mag_cal_norm_tol"], p["mag_cal_residual"], p["mag_cal_revert"])
>>> cal.feed(turning)                                                                     # doctest: +SKIP
>>> reading = m.mag - cal.in_use                                                          # doctest: +SKIP

The reading is ``m = C(q)ᵀ h B + o + n``. While the sensor turns ``|m − o|² = B²``,
linear in ``θ = [o; B² − oᵀo]``; its least-squares solution over the samples seen is
``Σ o = ½ d`` with ``Σ = Cov(m)``, ``d = Cov(m, |m|²)``. The fit keeps those moments and
``e = Var(|m|²)``, exponentially forgotten with the time constant ``tau`` of turning
(Welford's update, stable in float; a cumulative mean until ``tau`` of turning has been
seen, so the first seconds count fully):

    δ = m − μ,  μ ← μ + α δ,  Σ ← (1 − α)(Σ + α δδᵀ),
    δ_y = |m|² − ν,  ν ← ν + α δ_y,  d ← (1 − α)(d + α δ δ_y),  e ← (1 − α)(e + α δ_y²),
    α = max(1 − e^(−Δt/τ), Δt/T),  T the time fed so far.

The fit is ridge-regularised toward the offset in use, ``o* = o + (Σ + εI)⁻¹ (½ d −
Σ o)`` (by the adjugate, ``ε = ridge · B_ref²``): a direction the readings do not span
(the axis of a turn about one axis) stays where it was. ``B*² = ν − 2μᵀo* + o*ᵀo*``.
The excitation is read from ``Σ``'s invariants against the reference norm ``B_ref``:
``tr adj Σ / tr Σ``, within [λ₂/3, 2λ₂] of its middle eigenvalue (an arc of a circle),
and ``det Σ / tr adj Σ``, within [λ₃/3, λ₃] of its smallest (the sphere).

The offset in use moves to the fit (a ``jump``) only where the fit is the Earth's field
seen through an offset (DESIGN §13; each condition's reason in ``docs/estimator.md``):

- the readings it fits lie on its sphere: their RMS distance from it, from the
  moments ``√(e − 4 o*ᵀd + 4 o*ᵀΣo*) / 2B*²``, is below ``residual`` of the norm;
- the reading at hand agrees with it (``| |m − o*|² − B*² | < 2 tol B*²``);
- it has the Earth's norm and dip: ``|B*² − B_ref²| < 2 norm_tol B_ref²`` and the
  corrected reading's up component within ``dip_tol`` of the reference dip; or (the
  references may be those of a reading with an offset: an uncalibrated start) it
  explains the first reading's norm, at least twice as well as the offset in use does,
  and its dip;
- the readings span the sphere and it is more than ``step · B*`` away, or they span
  an arc about the vertical (the unknown axis component then leaves the heading alone)
  and it is more than ``realign · B*`` away.

A move made through the first reading re-learns the references (``relearn``), and one of
more than ``realign`` re-aligns the heading (``large``). A large move keeps the offset
it left as the ``held`` one: when for ``revert`` seconds the readings disagree with the
offset in use (their norm off by more than ``tol``) and agree with the held one (a
magnet taken off, a magnet the sensor was carried past and left), the two change places
(``reverted``). The moments are fed only while the sensor turns, so at rest the fit
holds, and once the offset has moved only by readings that agree with the fit."""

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


#: ``HardIron.state``'s values, what the calibration did at a sample: the calibration is
#: off; fitting (nothing decided); the offset moved to the fit; a fit that would have moved
#: it was refused as a disturbance (it disagrees with the Earth's field); the offset
#: returned to the held one.
STATES = ("off", "fitting", "accepted", "rejected", "reverted")


def sphere_spread(e, d, cov, offset):
    """The variance of ``|m|² − 2mᵀo`` over the readings of the moments (``e = Var(|m|²)``,
    ``d = Cov(m, |m|²)``, ``cov`` the upper triangle of ``Σ = Cov(m)``) for the offset
    ``o``: ``e − 4 oᵀd + 4 oᵀΣo``. At the fit it is the variance of the sphere's
    residual ``|m − o|² − B²``, which is ``2B (|m − o| − B)`` to first order."""
    return e - 4 * ca.dot(offset, d) + 4 * ca.dot(offset, ca.mtimes(_symmetric(cov), offset))


class HardIron:
    """The fit's signals on a model and what the model reads of them (:func:`hard_iron`):
    ``offset`` (the signal of the offset in use, body frame, the magnetometer's unit;
    columns ``off_x..z``), ``in_use`` (the offset at this sample: ``offset``'s rule, an
    expression of the values before this sample, so that the rules of signals declared
    before ``offset`` may read it), ``jump`` (the offset moves to the fit at this sample),
    ``relearn`` (the move came through the first reading: the references are re-learned),
    ``large`` (a relearning move of more than ``realign`` of the norm: the model re-aligns
    its heading), ``reverted`` and ``held_norm`` (the offset returns to the held one, whose
    reference norm that is), ``b2`` (the fit's squared norm) and ``state`` (the index in
    :data:`STATES` of what the calibration did at this sample; signal
    ``{name}_cal_state``, column ``cal_state``)."""

    def __init__(self, model, on, tau, tol, norm, dip, up, dip_tol, norm_tol, residual, revert, step, excitation,
                 ridge, realign, name):
        m = self.model = model
        self.fed_t = m.signal(f"{name}_fit_t", doc="time the sphere fit has been fed (turning)", unit="s")
        self.mu = m.signal(f"{name}_fit_mu", 3, doc="sphere fit: mean reading")
        self.cov = m.signal(f"{name}_fit_cov", 6, doc="sphere fit: covariance of the readings (xx, xy, xz, yy, yz, zz)")
        self.nu = m.signal(f"{name}_fit_nu", doc="sphere fit: mean squared norm of the readings")
        self.d = m.signal(f"{name}_fit_d", 3, doc="sphere fit: covariance of the readings with their squared norm")
        self.e = m.signal(f"{name}_fit_e", doc="sphere fit: variance of the readings' squared norm")
        self.first = m.signal(f"{name}_first", 6, init=ca.vertcat(m.mag, m.acc / ca.norm_2(m.acc)),
                              doc="the first reading and the up direction then, body frame")
        self.held = m.signal(f"{name}_held", 4, init=ca.vertcat(0, 0, 0, ca.norm_2(m.mag)),
                             doc="the offset a large move left and its reference norm (the revert's target)")
        self.miss_t = m.signal(f"{name}_miss_t", unit="s",
                               doc="time the readings have agreed with the held offset and not with the one in use")
        offset = self.offset = m.signal(f"{name}_offset", 3, columns=("off_x", "off_y", "off_z"),
                                        doc="hard-iron offset in use, body frame (the magnetometer's unit)")
        self.state = m.signal(f"{name}_cal_state", columns=("cal_state",),
                              doc="what the calibration did at this sample: " + ", ".join(
                                  f"{i} {s}" for i, s in enumerate(STATES)))
        self.tau = tau
        level = norm * norm
        fit, b2, trace, minors, det = sphere_fit(self.mu.prev, self.cov.prev, self.nu.prev, self.d.prev,
                                                 offset.prev, ridge * level)
        self.fit, self.b2 = fit, b2
        plane = minors > excitation[0] * level * trace  # λ₂: an arc of a circle
        sphere = ca.logic_and(plane, det > excitation[1] * level * minors)  # λ₃: the sphere
        corrected = m.mag - fit
        self.agrees = ca.fabs(ca.sumsqr(corrected) - b2) < 2 * tol * b2
        self.usable = ca.logic_and(on, m.mag_ok)
        self.trusted = ca.sumsqr(offset.prev) > 0  # an offset is in use
        cov = _symmetric(self.cov.prev)
        # On the sphere: the readings' RMS distance from it below residual · B*.
        on_sphere = sphere_spread(self.e.prev, self.d.prev, self.cov.prev, fit) < 4 * residual ** 2 * b2 * b2

        # The Earth's norm and dip: against the references, or the first reading's.
        inv_radius = 1 / smax(ca.sqrt(b2), TINY)
        dip_now = ca.dot(corrected, up) * inv_radius
        references = ca.logic_and(ca.fabs(b2 - level) < 2 * norm_tol * level, ca.fabs(dip_now - dip) < dip_tol)
        start = self.first.prev
        miss = ca.fabs(ca.sumsqr(start[0:3] - fit) - b2)
        first = ca.logic_and(miss < 2 * norm_tol * b2,
                             ca.logic_and(2 * miss < ca.fabs(ca.sumsqr(start[0:3] - offset.prev) - b2),
                                          ca.fabs(dip_now - ca.dot(start[0:3] - fit, start[3:6]) * inv_radius)
                                          < dip_tol))
        earth = ca.logic_or(references, first)
        moved = ca.sumsqr(fit - offset.prev)
        large = moved > realign ** 2 * b2
        vertical_arc = ca.dot(up, ca.mtimes(cov, up)) < excitation[1] * level  # the arc's axis is the vertical
        wanted = ca.logic_or(ca.logic_and(ca.logic_and(plane, vertical_arc), large),
                             ca.logic_and(sphere, moved > step ** 2 * b2))
        proposed = ca.logic_and(ca.logic_and(self.usable, self.agrees), wanted)
        self.jump = ca.logic_and(proposed, ca.logic_and(on_sphere, earth))
        self.relearn = ca.logic_and(self.jump, ca.logic_not(references))
        self.large = ca.logic_and(self.relearn, large)
        # The revert: the readings against the offset in use and the held one.
        held, held_norm = self.held.prev[0:3], self.held.prev[3]
        off_now = ca.fabs(ca.sumsqr(m.mag - offset.prev) - level) >= 2 * tol * level
        held_ok = ca.fabs(ca.sumsqr(m.mag - held) - held_norm * held_norm) < 2 * tol * held_norm * held_norm
        self.missing = ca.logic_and(ca.logic_and(self.usable, off_now), held_ok)
        self.reverted = ca.logic_and(ca.logic_and(self.missing, self.miss_t.prev + m.dt >= revert),
                                     ca.logic_not(self.jump))
        self.held_norm = held_norm
        self.in_use = ca.if_else(self.jump, fit, ca.if_else(self.reverted, held, offset.prev))
        m.update(offset, self.in_use)
        keep = ca.logic_and(ca.logic_and(self.jump, large), ca.logic_not(self.reverted))
        m.update(self.held, ca.if_else(ca.logic_or(keep, self.reverted), ca.vertcat(offset.prev, norm), self.held.prev))
        refused = ca.logic_and(proposed, ca.logic_not(self.jump))
        m.update(self.state, ca.if_else(ca.logic_not(on), 0, ca.if_else(self.jump, 2, ca.if_else(
            self.reverted, 4, ca.if_else(refused, 3, 1)))))

    def feed(self, turning):
        """The moments' rules: fed while ``turning`` and, once an offset is in use, only by
        readings that agree with the fit; the revert's clock: the time the readings have
        agreed with the held offset and not with the one in use (a reading that does
        not restarts it)."""
        m = self.model
        m.update(self.miss_t, ca.if_else(ca.logic_and(self.missing, ca.logic_not(self.reverted)),
                                         self.miss_t.prev + m.dt, 0))
        feed = ca.logic_and(ca.logic_and(self.usable, turning),
                            ca.logic_or(ca.logic_not(self.trusted), self.agrees))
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
        m.update(self.e, (1 - alpha) * (self.e.prev + alpha * dy * dy))


def hard_iron(model, on, tau, tol, norm, dip, up, dip_tol, norm_tol, residual, revert, step=0.02,
              excitation=(0.02, 0.005), ridge=0.005, realign=0.15, name="mag"):
    """Declare the sphere fit of the magnetometer on ``model`` (:class:`HardIron`; then
    give when it is fed with :meth:`HardIron.feed`). ``on``: the fit runs (else the
    offset stays 0); ``tau``: its forgetting time constant of turning, s; ``tol``: the
    fraction of the norm a reading may differ from the fit's; ``norm``, ``dip``: the
    model's reference norm of the field and up component of the unit field, before this
    sample; ``up``: the up direction in the body frame at this sample (the model's
    predicted tilt, which the magnetometer does not set); ``dip_tol``: how far the
    corrected reading's up component may be from the reference's; ``norm_tol``: the
    fraction of the reference norm the fit's radius may differ from it; ``residual``: the
    readings' RMS distance from the fit's sphere, over its radius, it may have; ``revert``:
    s the readings must agree with the held offset and not the one in use before the two
    change places; ``step``: the fraction of the norm the offset moves by at least once
    the directions span the sphere; ``excitation``: the middle and the smallest
    eigenvalue of the readings' covariance, over the squared norm, the fit needs to move
    the offset by more than ``realign`` (an arc about the vertical) and by ``step`` (the
    sphere); ``ridge``: over the squared norm, the ridge that keeps a direction the
    readings do not span where it was. The signals are named ``{name}_offset``,
    ``{name}_fit_t``, ``_fit_mu``, ``_fit_cov``, ``_fit_nu``, ``_fit_d``, ``_fit_e``,
    ``_first``, ``_held``, ``_miss_t`` and ``_cal_state``."""
    return HardIron(model, on, tau, tol, norm, dip, up, dip_tol, norm_tol, residual, revert, step, excitation, ridge,
                    realign, name)
