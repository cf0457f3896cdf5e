"""The estimator's configuration (:class:`Config`, made from ``parameters.PARAMETERS``)
and its presets.

Every setting is independent of the sample rate: the corrections of eq. 19 are time
constants (``tau_acc`` for the tilt, ``tau_mag`` for the heading), from which the
per-sample weights follow at each ``Δt`` (``time_weight``, ``docs/estimator.md``)::

    A = (e^(Δt/τ_acc) − 1)/4,   H = (e^(Δt/τ_mag) − 1)/4,   M = w_mag² A,   P = p_a²

so that a small tilt error decays by ``e^(−Δt/τ_acc)`` per sample, ``e^(−t/τ_acc)`` in
time, at any rate.
"""

from __future__ import annotations

import dataclasses
import math


from .parameters import BY_NAME, G0, PARAMETERS, markdown_table
from .symbolic.sensors import gravity, magnetic_field


class _ConfigMethods:
    """Methods of :class:`Config` (its fields come from ``parameters.PARAMETERS``)."""

    def __post_init__(self):
        self.validate()

    def validate(self):
        """Raise ``ValueError`` naming the first field out of range."""
        for p in PARAMETERS:
            p.check(getattr(self, p.name))
        if self.prediction != "gyro" and not self.joint_accel:
            raise ValueError(f"Config.prediction {self.prediction!r}: the spline predicts the whole state [q, a] "
                             "of the joint estimate (joint_accel, the paper preset)")

    def replace(self, **changes):
        """A copy with some fields changed (validated)."""
        unknown = sorted(set(changes) - set(BY_NAME))
        if unknown:
            raise ValueError(f"unknown Config field(s) {', '.join(unknown)}")
        return dataclasses.replace(self, **changes)

    def gravity(self):
        """Gravity vector in N."""
        return gravity(self.frame, self.g0)

    def north(self):
        """Unit north vector of N."""
        return magnetic_field(self.frame, 0.0)

    def up(self):
        """Unit up vector of N."""
        return -self.gravity() / self.g0

    def field(self, dip_deg):
        """Unit reference magnetic field in N for a dip in degrees."""
        return magnetic_field(self.frame, dip_deg)


def _doc():
    lines = ["Settings of the estimation-prediction AHRS, each rate-independent.", "", "Attributes:"]
    for p in PARAMETERS:
        unit = f"{p.unit}, " if p.unit else ""
        lines.append(f"    {p.name}: {unit}{p.doc} (default {p.default!r}, range {p.range_text()}).")
    return "\n".join(lines)


Config = dataclasses.make_dataclass(
    "Config", [(p.name, object, dataclasses.field(default=p.default)) for p in PARAMETERS],
    bases=(_ConfigMethods,), frozen=True, namespace={"__doc__": _doc(), "__module__": __name__},
)

#: The rate at which the paper states μ = ½ (its simulations run at 100 Hz).
PAPER_RATE_HZ = 100.0

#: Tuned on the BROAD trials at 285.7, 142.9, 95.2 and 47.6 Hz (``epahrs bench
#: --resample K``, K = 1, 2, 3, 6; ``docs/benchmarks.md``): what ``Estimator()``,
#: ``epahrs run`` and ``epahrs_config_default`` give. The accelerometer low-passed in N
#: (3 s) before the solve, the magnetometer for heading only, the bias from rest
#: detection alone.
DEFAULT = Config()

#: The paper's simulated scenarios (``epahrs demo``, NED): the full magnetometer vector
#: beside the heading-only term, the correction-driven bias observer and no low-pass.
SCENARIOS = Config(frame="NED", tau_acc=2.5, tau_mag=2.5, w_mag=1.0, start_tau_acc=0.015, bias_gain=0.2,
                   acc_lowpass_tau=math.inf, mag_cal=False, reading_lag=0.0)

#: The seed's method: identity weights on the residuals in SI units (W = I, P = I), μ = ½
#: at the paper's 100 Hz: ``A = μ/(1 − μ) · g² = g²``, so ``τ_acc = Δt / ln(1 + 4 g²)``
#: (1.68 ms); the full magnetometer vector at ``w_mag = 1/g`` of the accelerometer, the
#: acceleration prior ``P = g²`` (``p_a = g``); the prediction from the kinematic propagation
#: of the last estimate, its acceleration held (the reading of §4 closest to what the paper
#: reports; the demo compares it with the spline readings, ``docs/estimator.md``); the
#: correction-driven bias observer with the Gauss-Markov decay of eq. 16; no start-up ramp,
#: rest detection, gating or low-pass. With μ = ½ the per-sample problem is strongly
#: nonlinear: the solver runs to a tighter tolerance.
PAPER = Config(
    frame="NED", tau_acc=1 / (PAPER_RATE_HZ * math.log1p(4 * G0**2)), tau_mag=math.inf, w_mag=1 / G0, p_a=G0,
    start_tau_acc=1 / (PAPER_RATE_HZ * math.log1p(4 * G0**2)), start_time=0.0, prediction="gyro", accel_tau=math.inf,
    joint_accel=True, bias_gain=0.1, bias_tau=100.0, rest_bias=False, mag_norm_tol=math.inf, mag_dip_tol=math.inf,
    acc_lowpass_tau=math.inf, mag_cal=False, solve_tol=1e-7, reading_lag=0.0,
)

PRESETS = {"default": DEFAULT, "scenarios": SCENARIOS, "paper": PAPER}


def spline_n():
    """The spline length of the C build, which every preset shares (``EPAHRS_SPLINE_N``)."""
    sizes = {cfg.spline_n for cfg in PRESETS.values()}
    if len(sizes) != 1:
        raise ValueError(f"the presets must share one spline length for the C build, got {sizes}")
    return sizes.pop()


def preset(name="default", **changes):
    """A preset by name (:data:`PRESETS`), optionally with changes (validated)."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose one of {sorted(PRESETS)}")
    return PRESETS[name].replace(**changes)


def presets_table():
    """The presets as a Markdown table (``docs/estimator.md``)."""
    return markdown_table(PRESETS)
