"""The estimator's parameters, each declared once: name, default, unit, range, one line.

Everything else is made from :data:`PARAMETERS`: the :class:`~epahrs.Config` dataclass
and its validation, the built-in model's parameters (``epahrs/models/default.py``) and
so its C config struct (same names, same units) and ``epahrs_config_check``, and the
presets table of the documentation (:func:`markdown_table`).

Every parameter is rate-independent: corrections are time constants in seconds,
decays and low-passes too. The per-sample weights of eq. 19 are derived from them and
``Δt`` where the update recomputes what depends on ``Δt`` (``docs/estimator.md``,
"Rates").

Kinds: ``real`` (a float; in C ``epahrs_real``), ``enum`` (one of ``choices``; in C an
``int`` holding the index, with named constants), ``flag`` (a bool; in C an ``int`` 0 or
1), ``count`` (an int; in C an ``int``). ``runtime=False`` marks a setting the update
does not take, so no model declares it: the spline length fixes the shape of the
state, the field's dip is read by ``Estimator.init`` only.
"""

from __future__ import annotations

import dataclasses
import math
import numbers

INF = math.inf
G0 = 9.81  #: gravity magnitude, m/s²


@dataclasses.dataclass(frozen=True)
class Parameter:
    """One parameter: ``lo < v`` if ``lo_open`` else ``lo ≤ v``, and likewise at ``hi``
    (``hi = inf`` closed: an infinite time constant, "never")."""

    name: str
    default: object
    unit: str
    lo: float
    hi: float
    lo_open: bool
    hi_open: bool
    doc: str
    kind: str = "real"
    choices: tuple = ()
    runtime: bool = True

    def check(self, value):
        """``value`` for this parameter, or ``ValueError`` naming it."""
        if self.kind == "enum":
            if value not in self.choices:
                raise ValueError(f"Config.{self.name} must be one of {self.choices}, got {value!r}")
            return value
        if self.kind == "flag":
            if not isinstance(value, bool):
                raise ValueError(f"Config.{self.name} must be True or False, got {value!r}")
            return value
        if self.kind == "count" and (isinstance(value, bool) or not isinstance(value, int)):
            raise ValueError(f"Config.{self.name} must be an integer, got {value!r}")
        if value is None and self.default is None:
            return value
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise ValueError(f"Config.{self.name} must be a number, got {value!r}")
        v = float(value)
        if not self.contains(v):
            raise ValueError(f"Config.{self.name} out of range {self.range_text()}: {value!r}")
        return value

    def contains(self, v):
        """``v`` (a float) in the range; NaN never is."""
        above = self.lo < v if self.lo_open else self.lo <= v
        below = v < self.hi if self.hi_open else v <= self.hi
        return bool(above and below)

    def range_text(self):
        if self.kind == "enum":
            return "{" + ", ".join(self.choices) + "}"
        if self.kind == "flag":
            return "{True, False}"
        lo = f"{'(' if self.lo_open else '['}{_num(self.lo)}"
        return f"{lo}, {_num(self.hi)}{')' if self.hi_open else ']'}"

    @property
    def whole(self):
        """An enum, flag or count: the C config struct holds it, as every field, as an
        ``epahrs_real`` (the struct is the kernels' parameter vector), here a whole
        number."""
        return self.kind != "real"

    def number(self, value):
        """The value as the runtime vector holds it: the index of an enum, 0/1 for a
        flag, the float itself (``inf`` included) otherwise."""
        if self.kind == "enum":
            return float(self.choices.index(value))
        return float(value)


def _num(v):
    return "inf" if v == INF else ("-inf" if v == -INF else f"{v:g}")


def _p(name, default, unit, lo, hi, lo_open, hi_open, doc, **kw):
    return Parameter(name, default, unit, lo, hi, lo_open, hi_open, doc, **kw)


#: The parameters, in the order of the runtime vector and of the C config struct. The
#: defaults are the ``default`` preset (real data, any rate).
PARAMETERS = (
    _p("frame", "ENU", "", 0, 1, False, False, "navigation frame N: NED (x north, z down) or ENU (x east, y north, z up)",
       kind="enum", choices=("NED", "ENU")),
    _p("g0", G0, "m/s^2", 0, INF, True, True, "gravity magnitude"),
    _p("tau_acc", 1.6, "s", 0, INF, True, False, "tilt time constant: how fast the accelerometer corrects the attitude (inf: never)"),
    _p("tau_mag", 15.0, "s", 0, INF, True, False, "heading time constant of the heading-only magnetometer term (inf: off)"),
    _p("w_mag", 0.0, "", 0, INF, False, True, "weight of the full magnetometer vector term, relative to the accelerometer's (0: off)"),
    _p("p_a", 1.0, "", 0, INF, True, True, "weight of the acceleration prior, relative to the attitude prior, when a is "
       "estimated jointly with the tilt (joint_accel)"),
    _p("start_tau_acc", 0.02, "s", 0, INF, True, False, "tilt time constant right after init, ramped to tau_acc over start_time"),
    _p("start_time", 2.0, "s", 0, INF, False, True, "length of the start-up ramp (0: none)"),
    _p("prediction", "gyro", "", 0, 2, False, False, "gyro: q by the kinematic step, a held and decayed; spline: the whole "
       "state by the natural spline; gyro+spline: q by the kinematic step, a by the spline (the spline: with joint_accel only)",
       kind="enum", choices=("gyro", "spline", "gyro+spline")),
    _p("accel_tau", 0.05, "s", 0, INF, False, False, "decay of the held acceleration in gyro prediction (0: predicted as zero, inf: held)"),
    _p("bias_gain", 0.0, "1/s", 0, INF, False, True, "gain of the correction-driven gyro-bias observer (0: off)"),
    _p("bias_tau", INF, "s", 0, INF, True, False, "Gauss-Markov decay of the bias estimate (eq. 16; inf: none)"),
    _p("rest_bias", True, "", 0, 1, False, False, "take the gyro bias from rest detection", kind="flag"),
    _p("rest_gyr_th", math.radians(2.0), "rad/s", 0, INF, True, True, "at rest: the gyro within this of its low-pass"),
    _p("rest_acc_th", 0.5, "m/s^2", 0, INF, True, True, "at rest: the accelerometer within this of its low-pass"),
    _p("bias_max", math.radians(5.0), "rad/s", 0, INF, True, True, "largest plausible gyro bias (clamp; no rest above it)"),
    _p("rest_time", 1.5, "s", 0, INF, False, True, "how long the sensor must be still before the bias is taken"),
    _p("rest_lp_tau", 0.5, "s", 0, INF, True, False, "time constant of the rest detector's low-pass filters"),
    _p("mag_norm_tol", 0.1, "", 0, INF, True, False, "magnetometer off while the field norm is more than this fraction from the first sample's"),
    _p("mag_dip_tol", 0.1, "", 0, INF, True, False, "magnetometer off while sin(dip) is more than this from the reference's"),
    _p("acc_lowpass_tau", 3.0, "s", 0, INF, True, False, "low-pass of the accelerometer in N before the solve (inf: the raw sample)"),
    _p("solve_tol", 1e-5, "rad", 0, INF, True, True, "the solve stops once the error it estimates is below this"),
    _p("solve_max_iter", 10, "", 1, 100, False, False, "most Gauss-Newton steps per sample", kind="count"),
    _p("gyr_range", math.radians(2000.0), "rad/s", 0, INF, True, False, "gyro full scale: a reading at or beyond it restarts the start-up ramp"),
    _p("acc_range", 16 * G0, "m/s^2", 0, INF, True, False, "accelerometer full scale: a reading at or beyond it is left out"),
    _p("mag_cal", False, "", 0, 1, False, False, "estimate the magnetometer's hard-iron offset online, by a sphere fit "
       "while the sensor turns", kind="flag"),
    _p("mag_cal_tau", 14.0, "s", 0, INF, True, False, "forgetting time of the offset's sphere fit, in seconds of turning "
       "(inf: every sample kept)"),
    _p("mag_cal_norm_tol", 0.05, "", 0, INF, True, False, "a fit moves the offset only while its sphere's radius is "
       "within this fraction of the reference norm (or it explains the first reading's norm)"),
    _p("mag_cal_residual", 0.025, "", 0, INF, True, False, "a fit moves the offset only while the readings it fits are "
       "within this fraction of its radius of its sphere (RMS)"),
    _p("mag_cal_revert", 2.0, "s", 0, INF, False, False, "the offset returns to the one a large move left after the "
       "readings have agreed with that one, and not with the offset in use, for this long"),
    _p("reading_lag", 0.5, "", 0, 1, False, False, "the accelerometer and magnetometer samples describe the instant this "
       "fraction of the sample interval before the sample's time (0.5: the interval's mean, as a sensor's decimation "
       "filter or a resampled log gives; 0: the instant, as the simulator gives)"),
    _p("joint_accel", False, "", 0, 1, False, False, "estimate a jointly with the tilt in eq. 19's accelerometer term "
       "(the paper: a model of its own, epahrs/models/default.py's paper_model); else a is each sample's accelerometer "
       "less gravity in N at the propagated attitude", kind="flag", runtime=False),
    _p("spline_n", 4, "", 3, 100, False, False, "past estimates the spline runs through", kind="count", runtime=False),
    _p("mag_dip_deg", None, "deg", -90, 90, True, True, "dip of the reference field (None: read from the first sample at init)",
       runtime=False),
)

BY_NAME = {p.name: p for p in PARAMETERS}


def markdown_table(presets):
    """The presets table: one row per parameter, one column per preset (``{name:
    Config}``), then unit, range and meaning."""
    names = list(presets)
    head = "| parameter | " + " | ".join(f"`{n}`" for n in names) + " | unit | range | meaning |"
    rows = [head, "|" + "---|" * (len(names) + 4)]
    for p in PARAMETERS:
        values = [_cell(getattr(presets[n], p.name)) for n in names]
        rows.append(f"| `{p.name}` | " + " | ".join(values) + f" | {p.unit} | {p.range_text()} | {p.doc} |")
    return "\n".join(rows)


def _cell(v):
    if isinstance(v, float):
        return "inf" if v == INF else f"{v:.4g}"
    return str(v)
