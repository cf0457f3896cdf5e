"""Estimator configuration, its two presets and its runtime parameter vector.

The objective of eq. 19 (DESIGN §3), with every residual made dimensionless::

    f(x) = ½ μ [ w_acc² ‖(C(q)(a − g) − y_A)/|g|‖² + w_mag² ‖C(q) h − y_M‖²
                 + w_head² ‖e_head(q, y_M)‖² ]
         + ½ (1 − μ) [ p_q² ‖q̂ − q‖² + p_a² ‖(â − a)/|g|‖² ]

``h`` and ``y_M`` are unit vectors (only the field's direction and dip matter) and
``e_head`` is the heading-only magnetometer residual (DESIGN §4a). Only ratios
matter; for small corrections the per-sample tilt gain is about
``k = μ w_acc² / (μ w_acc² + (1 − μ) p_q² / 4)``, a tilt time constant of
``Δt / k`` (see :meth:`Config.time_constants`).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .symbolic.sensors import FRAMES, G0, gravity, magnetic_field

PREDICTIONS = ("gyro", "spline", "gyro+spline")

#: Names of the runtime parameter vector, in order (the generated C config struct
#: has the same fields). Structural settings (spline length, Newton iterations) are
#: fixed when the CasADi Functions are built.
PARAM_NAMES = (
    "mu", "mu_start", "start_time", "w_acc", "w_mag", "w_head", "p_q", "p_a",
    "g_x", "g_y", "g_z", "north_x", "north_y", "north_z", "h_x", "h_y", "h_z",
    "spline_q", "spline_a", "accel_rate",
    "bias_gain", "bias_rate",
    "rest_on", "rest_gyr_th", "rest_acc_th", "bias_max", "rest_time", "rest_lp_rate",
    "mag_norm_th", "mag_dip_th", "acc_n_rate",
    "solve_tol", "solve_max_iter", "gyr_range", "acc_range",
)
PARAM_INDEX = {name: i for i, name in enumerate(PARAM_NAMES)}

#: One line on each runtime parameter (the generated C config struct's comments).
PARAM_DOCS = {
    "mu": "trade-off mu of eq. 19 in (0, 1), after the start-up ramp",
    "mu_start": "mu right after init, ramped linearly down to mu",
    "start_time": "s, length of the start-up ramp (0: none)",
    "w_acc": "weight of the accelerometer residual (dimensionless)",
    "w_mag": "weight of the full magnetometer residual",
    "w_head": "weight of the heading-only magnetometer residual",
    "p_q": "weight of the quaternion prior",
    "p_a": "weight of the acceleration prior",
    "g_x": "gravity in N, m/s^2 (NED: 0 0 9.81, ENU: 0 0 -9.81)",
    "g_y": "", "g_z": "",
    "north_x": "unit north vector of N (NED: 1 0 0, ENU: 0 1 0)",
    "north_y": "", "north_z": "",
    "h_x": "unit reference magnetic field in N", "h_y": "", "h_z": "",
    "spline_q": "1: quaternion predicted by the spline, 0: by the gyro",
    "spline_a": "1: acceleration predicted by the spline, 0: held and decayed",
    "accel_rate": "1/s, decay rate of the held acceleration (1/accel_tau)",
    "bias_gain": "1/s, gain of the correction-driven bias observer",
    "bias_rate": "1/s, Gauss-Markov decay rate of the bias estimate (1/tau, eq. 16)",
    "rest_on": "1: bias from rest detection, 0: off",
    "rest_gyr_th": "rad/s, max deviation of the gyro from its low-pass at rest",
    "rest_acc_th": "m/s^2, max deviation of the accelerometer from its low-pass at rest",
    "bias_max": "rad/s, largest plausible bias (clamp; no rest above it)",
    "rest_time": "s, how long the sensor must be still",
    "rest_lp_rate": "1/s, rate of the rest detector's low-pass filters",
    "mag_norm_th": "relative field-norm tolerance; beyond it the magnetometer is ignored",
    "mag_dip_th": "tolerance on sin(dip) against the reference; beyond it the magnetometer is ignored",
    "acc_n_rate": "1/s, low-pass of the accelerometer in N (0: the raw sample)",
    "solve_tol": "rad, the solve of eq. 19 stops once the error it estimates is below it",
    "solve_max_iter": "most Gauss-Newton steps per sample (an integer >= 1)",
    "gyr_range": "rad/s, gyro full scale: a reading at or beyond it restarts the start-up schedule",
    "acc_range": "m/s^2, accelerometer full scale: a reading at or beyond it is not used",
}


#: Range ``(lo, hi, lo_open, hi_open)`` of each runtime parameter: ``lo < v`` if
#: ``lo_open`` else ``lo ≤ v``, and likewise at ``hi`` (an infinite time constant is a
#: rate of 0, an infinite tolerance 1e30). ``epahrs_config_check`` tests the same.
BIG = 1e30
_NONNEG, _POS, _ANY, _UNIT = (0, BIG, False, False), (0, BIG, True, False), (-BIG, BIG, False, False), (0, 1, False, False)
PARAM_RANGES = {
    "mu": (0, 1, True, True), "mu_start": (0, 1, True, True), "start_time": _NONNEG,
    "w_acc": _NONNEG, "w_mag": _NONNEG, "w_head": _NONNEG, "p_q": _POS, "p_a": _POS,
    **{k: _ANY for k in ("g_x", "g_y", "g_z", "north_x", "north_y", "north_z", "h_x", "h_y", "h_z")},
    "spline_q": _UNIT, "spline_a": _UNIT, "accel_rate": _NONNEG,
    "bias_gain": _NONNEG, "bias_rate": _NONNEG, "rest_on": _UNIT,
    "rest_gyr_th": _POS, "rest_acc_th": _POS, "bias_max": _POS,
    "rest_time": _NONNEG, "rest_lp_rate": _NONNEG,
    "mag_norm_th": _POS, "mag_dip_th": _POS, "acc_n_rate": _NONNEG,
    "solve_tol": _POS, "solve_max_iter": (1, 100, False, False),
    "gyr_range": _POS, "acc_range": _POS,
}


def _rate(tau):
    """``1/τ`` with ``τ = inf`` → 0 (no decay)."""
    return 0.0 if math.isinf(tau) else 1.0 / tau


@dataclasses.dataclass(frozen=True)
class Config:
    """Settings of the estimation-prediction AHRS (DESIGN §3-4).

    Attributes:
        frame: navigation frame, ``"NED"`` or ``"ENU"``; fixes the gravity vector.
        g0: gravity magnitude in m/s².
        mag_dip_deg: dip of the reference field (positive down); ``None`` estimates
            it from the first accelerometer/magnetometer sample at ``init``.
        mu: trade-off μ ∈ (0, 1) of eq. 19 between measurements and prediction.
        mu_start: μ right after ``init`` (``None``: ``mu``), ramped linearly down to ``mu`` over
            ``start_time`` seconds, so an arbitrary start converges quickly.
        start_time: s, length of that start-up ramp (0: none).
        w_acc, w_mag, w_head: weights W of the accelerometer, full magnetometer and
            heading-only magnetometer residuals (dimensionless, ≥ 0).
        p_q, p_a: weights P of the quaternion and acceleration prior (> 0).
        prediction: ``"gyro"`` (quaternion by kinematics, acceleration held and
            decayed with ``accel_tau``), ``"spline"`` (whole state by the natural
            spline, the paper's literal reading) or ``"gyro+spline"`` (quaternion
            by kinematics, acceleration by spline).
        spline_n: number of past estimates the spline runs through (≥ 3).
        accel_tau: s, decay of the held acceleration in ``gyro`` mode
            (``inf``: held; ``0``: predicted as zero).
        bias_gain: 1/s, gain of the correction-driven bias observer (DESIGN §4).
        bias_tau: s, Gauss-Markov decay of the bias estimate (eq. 16; ``inf``: none).
        rest_bias: estimate the gyro bias from rest detection (DESIGN §4a).
        rest_gyr_th: rad/s, max deviation of the gyro from its low-pass at rest.
        rest_acc_th: m/s², max deviation of the accelerometer from its low-pass.
        bias_max: rad/s, largest plausible gyro bias: the estimate is clamped to
            ±bias_max per axis and rest is not detected above it.
        rest_time: s, how long both must hold before the bias is taken.
        rest_lp_tau: s, time constant of the rest-detection low-pass filters.
        mag_norm_tol: the magnetometer terms are off while the field's norm is
            more than this fraction away from the first sample's (``inf``: never).
        mag_dip_tol: ... or while ``sin(dip)`` differs from the reference's by more
            than this (``inf``: never).
        acc_lowpass_tau: s, low-pass the accelerometer in N before the solve
            (``inf``: off, the raw sample is used).
        solve_tol: rad, the embedded solver (Gauss-Newton on the manifold from the
            prediction) stops once the error it estimates is below this
            (``problem.embedded_solve``).
        solve_max_iter: most Gauss-Newton steps per sample.
        gyr_range: rad/s, the gyro's full scale: a sample with a component at or
            beyond it is an over-range, after which the propagated attitude is lost:
            the sample's gyro is not used and the start-up schedule starts again, whose
            high gain re-initialises the estimate from the accelerometer and the
            magnetometer (bias kept). ``inf``: never.
        acc_range: m/s², the accelerometer's full scale: a saturated sample (a
            component at or beyond it) does not enter the solve. ``inf``: never.
    """

    frame: str = "NED"
    g0: float = G0
    mag_dip_deg: float | None = None
    mu: float = 1e-3
    mu_start: float | None = 0.2
    start_time: float = 2.0
    w_acc: float = 1.0
    w_mag: float = 1.0
    w_head: float = 1.0
    p_q: float = 1.0
    p_a: float = 1.0
    prediction: str = "gyro"
    spline_n: int = 4
    accel_tau: float = 0.05
    bias_gain: float = 0.2
    bias_tau: float = math.inf
    rest_bias: bool = True
    rest_gyr_th: float = math.radians(2.0)
    rest_acc_th: float = 0.5
    bias_max: float = math.radians(5.0)
    rest_time: float = 1.5
    rest_lp_tau: float = 0.5
    mag_norm_tol: float = 0.1
    mag_dip_tol: float = 0.1
    acc_lowpass_tau: float = math.inf
    solve_tol: float = 1e-5
    solve_max_iter: int = 10
    gyr_range: float = math.radians(2000.0)
    acc_range: float = 16 * G0

    def __post_init__(self):
        self.validate()

    def validate(self):
        """Raise ``ValueError`` naming the first field out of range."""
        if self.frame not in FRAMES:
            raise ValueError(f"Config.frame must be one of {FRAMES}, got {self.frame!r}")
        if self.prediction not in PREDICTIONS:
            raise ValueError(f"Config.prediction must be one of {PREDICTIONS}, got {self.prediction!r}")
        checks = {
            "g0": self.g0 > 0,
            "mu": 0 < self.mu < 1,
            "mu_start": self.mu_start is None or 0 < self.mu_start < 1,
            "start_time": self.start_time >= 0,
            "w_acc": self.w_acc >= 0,
            "w_mag": self.w_mag >= 0,
            "w_head": self.w_head >= 0,
            "p_q": self.p_q > 0,
            "p_a": self.p_a > 0,
            "spline_n": isinstance(self.spline_n, int) and self.spline_n >= 3,
            "accel_tau": self.accel_tau >= 0,
            "bias_gain": self.bias_gain >= 0,
            "bias_tau": self.bias_tau > 0,
            "rest_gyr_th": self.rest_gyr_th > 0,
            "rest_acc_th": self.rest_acc_th > 0,
            "bias_max": self.bias_max > 0,
            "rest_time": self.rest_time >= 0,
            "rest_lp_tau": self.rest_lp_tau > 0,
            "mag_norm_tol": self.mag_norm_tol > 0,
            "mag_dip_tol": self.mag_dip_tol > 0,
            "acc_lowpass_tau": self.acc_lowpass_tau > 0,
            "solve_tol": self.solve_tol > 0,
            "solve_max_iter": isinstance(self.solve_max_iter, int) and 1 <= self.solve_max_iter <= 100,
            "gyr_range": self.gyr_range > 0,
            "acc_range": self.acc_range > 0,
        }
        for name, ok in checks.items():
            value = getattr(self, name)
            if not ok or (isinstance(value, float) and math.isnan(value)):
                raise ValueError(f"Config.{name} out of range: {value!r}")
        if self.mag_dip_deg is not None and not -90 < self.mag_dip_deg < 90:
            raise ValueError(f"Config.mag_dip_deg out of range: {self.mag_dip_deg!r}")

    def replace(self, **changes):
        """A copy with some fields changed (validated)."""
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

    def params(self, h):
        """The runtime parameter vector (order of :data:`PARAM_NAMES`), given the
        unit reference field ``h`` in N."""
        h = np.asarray(h, dtype=float).ravel()
        if h.shape != (3,):
            raise ValueError(f"h must have 3 components, got shape {h.shape}")
        if not np.all(np.isfinite(h)):
            raise ValueError(f"h is not finite: {h.tolist()}")
        g = self.gravity()
        north = self.north()
        spline_q = 1.0 if self.prediction == "spline" else 0.0
        spline_a = 0.0 if self.prediction == "gyro" else 1.0
        accel_rate = math.inf if self.accel_tau == 0 else _rate(self.accel_tau)
        values = dict(
            mu=self.mu, mu_start=self.mu if self.mu_start is None else self.mu_start, start_time=self.start_time, w_acc=self.w_acc, w_mag=self.w_mag, w_head=self.w_head,
            p_q=self.p_q, p_a=self.p_a,
            g_x=g[0], g_y=g[1], g_z=g[2], north_x=north[0], north_y=north[1], north_z=north[2],
            h_x=h[0], h_y=h[1], h_z=h[2],
            spline_q=spline_q, spline_a=spline_a, accel_rate=min(accel_rate, 1e30),
            bias_gain=self.bias_gain, bias_rate=_rate(self.bias_tau),
            rest_on=float(self.rest_bias), rest_gyr_th=self.rest_gyr_th,
            rest_acc_th=self.rest_acc_th, bias_max=self.bias_max, rest_time=self.rest_time,
            rest_lp_rate=_rate(self.rest_lp_tau),
            mag_norm_th=min(self.mag_norm_tol, 1e30), mag_dip_th=min(self.mag_dip_tol, 1e30),
            acc_n_rate=_rate(self.acc_lowpass_tau),
            solve_tol=self.solve_tol, solve_max_iter=float(self.solve_max_iter),
            gyr_range=min(self.gyr_range, BIG), acc_range=min(self.acc_range, BIG),
        )
        return np.array([values[n] for n in PARAM_NAMES], dtype=float)

    def time_constants(self, rate_hz):
        """Approximate tilt and heading time constants (s) at a sample rate.

        From the small-correction gains ``k = μ w² / (μ w² + (1 − μ) p_q²/4)``
        (acceleration held); ``inf`` where the weight is zero.
        """
        if not rate_hz > 0:
            raise ValueError(f"rate_hz must be > 0, got {rate_hz!r}")
        def tau(w2):
            if w2 == 0:
                return math.inf
            k = self.mu * w2 / (self.mu * w2 + (1 - self.mu) * self.p_q**2 / 4)
            return 1.0 / (k * rate_hz)

        return {"tilt_s": tau(self.w_acc**2), "heading_s": tau(self.w_head**2 + self.w_mag**2)}


#: The seed's method taken literally: μ = ½ and identity weights W = I, P = I on the
#: residuals in SI units (m/s² and unit field; in the dimensionless form above that
#: is w_mag = p_q = 1/|g|), the whole state predicted by the natural spline, the
#: correction-driven bias observer with the Gauss-Markov decay of eq. 16, the full
#: magnetometer vector, no start-up schedule and no rest detection. With μ = ½ the
#: per-sample problem is strongly nonlinear and Gauss-Newton converges linearly: the
#: embedded solver runs to a tighter tolerance (about three steps per sample).
PAPER = Config(
    mu=0.5, mu_start=None, start_time=0.0,
    w_acc=1.0, w_mag=1.0 / G0, w_head=0.0, p_q=1.0 / G0, p_a=1.0,
    prediction="spline", spline_n=4, bias_gain=0.1, bias_tau=100.0,
    rest_bias=False, mag_norm_tol=math.inf, mag_dip_tol=math.inf, solve_tol=1e-7,
)

#: Tuned on the paper's scenarios and extended (DESIGN §4a): gyro prediction with
#: the acceleration decaying to zero (τ = 50 ms), the full magnetometer plus a
#: heading-only term of equal weight, a start-up schedule (μ from 0.2 down to
#: 1e-3 over 2 s; then a tilt time constant of 2.5 s at 100 Hz), a bias observer
#: that starts after it, and rest detection for the bias.
DEFAULT = Config()

#: Tuned on the eight BROAD trials (285.7 Hz, ENU; README "Real data", `epahrs tune`):
#: the accelerometer low-passed in N (τ = 3 s) before the solve, so translational
#: acceleration averages out; μ = 5e-4 (a tilt time constant of 1.75 s at that rate
#: on the filtered input); the magnetometer for heading only, at about a tenth of the
#: tilt's gain; the bias from rest detection alone (the correction-driven observer
#: integrates the disturbances of real motion).
BROAD = DEFAULT.replace(frame="ENU", mu=5e-4, w_mag=0.0, w_head=0.32, bias_gain=0.0, acc_lowpass_tau=3.0)

PRESETS = {"default": DEFAULT, "paper": PAPER, "broad": BROAD}


def preset(name, **changes):
    """A preset by name (``"default"`` or ``"paper"``), optionally with changes."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose one of {sorted(PRESETS)}")
    return PRESETS[name].replace(**changes)
