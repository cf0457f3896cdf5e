"""The built-in estimator as a toolkit model (DESIGN §3, §4, §12; ``docs/toolkit.md``).

>>> from epahrs.models.default import model, preset
>>> est = ModelEstimator(model, params=preset("default"))       # doctest: +SKIP

Eq. 19 at every sample over the state ``x = [q, a]``: the accelerometer, the full
magnetometer vector and the heading-only magnetometer terms, the attitude and
acceleration priors, with the weights of time constants (``time_weight``). Around the
solve, the signals (states with a rule, not solved for) the built-in estimator keeps:

- ``hist``: the estimates before the last, for the spline's extrapolation (paper §4;
  the joint model's only, whose prediction may be the spline's);
- ``time``: the time since the start (the start-up schedule), restarted by a gyro
  over-range;
- ``acc_n``: the accelerometer low-passed in N with the propagated attitude
  (``acc_lowpass_tau``; translational acceleration averages out in N, gravity does not);
- ``acc_free``: the previous sample's accelerometer less gravity in N, from which the
  acceleration is extrapolated over the readings' lag (``reading_lag``: a reading
  averaged over its interval describes its middle; the readings are turned to the
  sample, ``toolkit.at_sample``; the model apart from the tilt's only);
- ``mag_fit_*``, ``mag_offset``, ``mag_first``, ``mag_held``, ``mag_miss_t``,
  ``mag_cal_state``: the magnetometer's hard-iron offset (``mag_cal``, off in the
  default preset), fitted online while the sensor turns and used only where the fit is
  the Earth's field seen through an offset (``toolkit.hard_iron``; DESIGN §13),
  subtracted from every reading; a move through the first reading of more than 15 % of
  the norm re-aligns the heading at that sample, and the offset returns to the one it
  left when the readings agree with that one again;
- ``mag_norm``, ``mag_dip``: the reference field's norm and dip for the disturbance
  gates (the first reading's; the norm the fit's when a move through the first reading
  re-learns it, the held offset's on a return, the dip the corrected reading's after
  such a move of more than 15 %);
- ``gyr_lp``, ``acc_lp``, ``rest_t``: the rest detector;
- ``head_w``: the heading weight accumulated since the last magnetometer sample (a
  magnetometer slower than the IMU, or none: DESIGN §13);
- ``bias``: the gyro bias, from the correction-driven observer (eq. 8, eq. 16) or, at
  rest, the low-passed gyro.

A sample without a magnetometer (``mag_ok`` 0) corrects the tilt with the accelerometer
and leaves the heading to the bias-corrected gyro.

The presets ``default``, ``scenarios`` and ``paper`` of ``epahrs.config`` are its
parameter sets (:func:`preset`).
"""

import math
from types import SimpleNamespace

import casadi as ca

from epahrs.config import PRESETS
from epahrs.toolkit import (MAX_STEPS_PER_TAU, Model, at_sample, clamp, closed_form_step, conjugate, decay, hard_iron,
                            history_length, inverse_norm, product, propagate, rotate_to_body, rotate_to_nav,
                            rotate_unit_to_body, smax, smin, spline_coefficients, time_weight, unit_or_zero, within_range)

#: The built-in's runtime parameters after the base ones (``epahrs.parameters``).
PARAMETERS = ("tau_acc", "tau_mag", "w_mag", "p_a", "start_tau_acc", "start_time", "prediction", "accel_tau",
              "bias_gain", "bias_tau", "rest_bias", "rest_gyr_th", "rest_acc_th", "bias_max", "rest_time",
              "rest_lp_tau", "mag_norm_tol", "mag_dip_tol", "acc_lowpass_tau", "gyr_range", "acc_range", "mag_cal",
              "mag_cal_tau", "mag_cal_norm_tol", "mag_cal_residual", "mag_cal_revert", "reading_lag")
SPLINE_N = PRESETS["default"].spline_n
#: The parameters of the joint model only: the spline's prediction of the whole state.
JOINT_ONLY = ("prediction",)
#: The parameters of the magnetometer's online calibration (a model made without it:
#: :data:`lean_model`).
CALIBRATION = ("mag_cal", "mag_cal_tau", "mag_cal_norm_tol", "mag_cal_residual", "mag_cal_revert")
#: The largest heading weight, time_weight's at Δt/τ = MAX_STEPS_PER_TAU.
HEAD_WEIGHT_CAP = 0.25 * math.expm1(MAX_STEPS_PER_TAU)
#: The magnetometer's sphere fit is fed while the bias-corrected gyro turns faster than
#: this, rad/s (``toolkit.calibration``).
CAL_RATE = 0.05
#: At a move of the offset by more than 15 % of the norm the heading is re-aligned at
#: once: the accelerometer and full magnetometer terms get these weights (the prior's
#: is 1) for that sample, so the tilt holds and the heading turns to the corrected
#: reading's (the heading-only term would settle at 180° from an error over 90°).
REALIGN_WEIGHT = (1000.0, 100.0)
#: The parameters of the smoother's velocity (``make(velocity=True)``, after the
#: others; ``docs/smoothing.md``, "The velocity"): name, default (s), meaning.
VELOCITY_PARAMETERS = (
    ("vel_leak_tau", 30.0, "the velocity forgets the accelerometer over this time (an accelerometer bias "
     "integrates to a bounded velocity)"),
    ("vel_noise_time", 0.11, "the velocity's process noise per sample: gravity acting for this time"),
    ("vel_bound_tau", 12.0, "time constant of the velocity's bound to zero (its weight Δt/τ, as a filter's "
     "measurement)"),
)


def make(name="epahrs", closed_form=True, joint=False, calibrate=True, velocity=False):
    """The built-in model, a new :class:`~epahrs.toolkit.Model` named ``name`` (the
    prefix of its C names), and its parts by name (``parts.q``, ``parts.y_mag``,
    ``parts.field_ok``, …) for a model that extends it (``docs/toolkit.md``,
    ``examples/default_with_mag_offset.py``). Its closed-form step is registered (unless
    ``closed_form`` is false): a block or a term added to the model leaves it, and the
    generic step takes its place. ``joint``: the acceleration estimated jointly with
    the tilt, in the accelerometer term (eq. 19 as the paper writes it: the ``paper``
    preset's model, :data:`paper_model`); else apart (the ``default`` and ``scenarios``
    presets). ``velocity``: with the smoother's velocity block (the model the smoother
    solves last, ``model.smoothing``; ``docs/smoothing.md``, "The velocity")."""
    m = Model(name, doc="the estimation-prediction AHRS of Salmeron-Quiroz et al. (the built-in)")
    p = {name: m.symbol(name) for name in ("frame", "g0", "solve_tol", "solve_max_iter")}
    p.update({name: m.parameter(name) for name in PARAMETERS
              if (joint or name not in JOINT_ONLY) and (calibrate or name not in CALIBRATION)})

    q = m.quaternion("q")
    a = m.vector("acceleration", 3, unit="m/s^2", doc="inertial acceleration in N", columns=("ax", "ay", "az"))

    # ------------------------------------------------------------------ signals, before the solve
    if joint:  # the spline's extrapolation of the whole state (paper §4)
        older = history_length(SPLINE_N) - 1
        hist = m.signal("hist", 7 * older, init=ca.repmat(ca.vertcat(q.x, a.x), older, 1),
                        doc="the estimates [q, a] before the last, oldest first")
    time = m.signal("time", doc="time since the start (the start-up schedule)", unit="s")
    acc_n = m.signal("acc_n", 3, doc="accelerometer low-passed in N", unit="m/s^2")
    gyr_lp = m.signal("gyr_lp", 3, doc="low-passed gyro (rest detection)", unit="rad/s")
    acc_lp = m.signal("acc_lp", 3, init=m.acc, doc="low-passed accelerometer (rest detection)", unit="m/s^2")
    rest_t = m.signal("rest_t", doc="time the sensor has been still", unit="s")
    head_w = m.signal("head_w", doc="heading weight since the last magnetometer sample, before this one")
    bias = m.signal("bias", 3, doc="gyro bias estimate", unit="rad/s", columns=("bx", "by", "bz"))
    # The magnetometer's hard-iron offset, fitted while the sensor turns (DESIGN §13).
    omega = m.gyr - bias.prev  # the bias-corrected gyro
    turning = ca.sumsqr(omega) > CAL_RATE ** 2
    mag_norm = m.signal("mag_norm", init=ca.norm_2(m.mag), start=0,  # 0: the next sample's
                        doc="reference field norm: the first sample's, the fit's when a move re-learns it")
    mag_dip = m.signal("mag_dip", init=ca.dot(m.field, m.up) / ca.norm_2(m.field),
                       doc="reference up component of the unit field (sin of the dip): the first reading's, "
                           "re-learned when the offset moves")
    up_body = rotate_unit_to_body(q.hat, m.up)
    if calibrate:
        cal = hard_iron(m, p["mag_cal"], p["mag_cal_tau"], p["mag_norm_tol"], mag_norm.prev, mag_dip.prev, up_body,
                        p["mag_dip_tol"], p["mag_cal_norm_tol"], p["mag_cal_residual"], p["mag_cal_revert"])
        cal.feed(turning)
        offset, relearn_norm, realign = cal.in_use, cal.relearn, cal.large
    else:
        offset, relearn_norm, realign = ca.SX.zeros(3), ca.SX(0), ca.SX(0)

    # ------------------------------------------------------------------ prediction (paper §4, eq. 9)
    gyro_ok = within_range(m.gyr, p["gyr_range"])  # an over-range gyro is left out and restarts the schedule
    q_prop = propagate(q.prev, omega, gyro_ok * m.dt)
    a_held = decay(m.dt, p["accel_tau"]) * a.prev
    if joint:
        coef = spline_coefficients(SPLINE_N)[-(older + 1):]
        spline = sum(float(c) * x for c, x in zip(coef, [hist.prev[7 * i:7 * i + 7] for i in range(older)]
                                                  + [ca.vertcat(q.prev, a.prev)]))
        mode = p["prediction"]  # 0: gyro, 1: spline, 2: gyro+spline
        q_base = ca.if_else(mode == 1, spline[0:4], q_prop)
        a_pred = ca.if_else(mode >= 1, spline[4:7], a_held)
        m.update(hist, ca.vertcat(hist.prev[7:], q.prev, a.prev))
        m.bridge(hist, ca.vertcat(hist.prev[7:], q.prev, a.prev))
    else:
        q_base, a_pred = q_prop, a_held
    m.predict(q, q_base)  # renormalised by the toolkit
    # The acceleration (docs/estimator.md, "The acceleration"): jointly with the tilt in
    # the accelerometer term (joint, the paper: predicted as above, the prior P = p_a²
    # against the tilt), or apart: predicted as the accelerometer less gravity in N at the
    # propagated attitude and held there by its prior, the tilt term not seeing it (a
    # sample bridged by the gyro predicts it as above).
    # The readings describe the instant reading_lag·Δt before the sample (the interval's
    # middle for a mean over it): turned into the body frame at the sample (at_sample).
    lag = gyro_ok * (p["reading_lag"] * m.dt)
    acc = at_sample(m.acc, omega, lag)
    acc_nav = rotate_to_nav(q_prop, acc)  # the accelerometer in N at the propagated attitude
    if joint:
        m.predict(a, a_pred)
    else:
        # The acceleration at the sample: the reading's, extrapolated over its lag from
        # the previous sample's (none at the start: the first is its own previous).
        free = acc_nav + m.gravity
        acc_free = m.signal("acc_free", 3, init=rotate_to_nav(q.x, m.acc) + m.gravity, unit="m/s^2",
                            doc="the previous sample's accelerometer less gravity in N, at its reading's instant")
        m.update(acc_free, free)
        m.predict(a, free + p["reading_lag"] * (free - acc_free.prev))
        m.bridge(a, a_pred)

    # ------------------------------------------------------------------ measurement, gates, schedule
    t = ca.if_else(gyro_ok, time.prev, 0)
    m.update(time, t + m.dt)
    ramp = ca.if_else(p["start_time"] > 0, smax(0, 1 - t * (1 / smax(p["start_time"], 1e-12))), 0)
    acc_ok = within_range(m.acc, p["acc_range"])  # a saturated accelerometer is left out
    if velocity:  # the accelerometer less gravity in N integrated (a saturated one: the last acceleration)
        v = m.vector("velocity", 3, unit="m/s", doc="velocity in N (the smoother's)", columns=("vx", "vy", "vz"))
        vel = {name: m.parameter(name, default, "s", 0, math.inf, lo_open=True, doc=doc)
               for name, default, doc in VELOCITY_PARAMETERS}
        m.predict(v, decay(m.dt, vel["vel_leak_tau"]) * v.prev
                  + ca.if_else(acc_ok, acc_nav + m.gravity, a.prev) * m.dt)
    lowpass = p["acc_lowpass_tau"] < ca.inf
    alpha = ca.if_else(ca.logic_or(ramp > 0, t <= 0), 1, 1 - decay(m.dt, p["acc_lowpass_tau"]))
    moved = ca.if_else(acc_ok, acc_n.prev + alpha * (acc_nav - acc_n.prev), acc_n.prev)
    m.update(acc_n, ca.if_else(lowpass, moved, acc_n.prev))
    y_acc = ca.if_else(lowpass, rotate_to_body(q_prop, acc_n.now), acc)
    # The reading less the offset in use (zero with mag_cal off). A sample without a
    # magnetometer (mag_ok 0, mag zero): its terms are gated off, and the body's x axis
    # stands in for the reading, so that nothing divides by zero.
    mag = m.mag_ok * at_sample(m.mag - offset, omega, lag) + ca.vertcat(1 - m.mag_ok, 0, 0)
    inv_norm = inverse_norm(mag)
    y_mag, norm = mag * inv_norm, ca.sumsqr(mag) * inv_norm
    # The references: the norm the first corrected reading's (a start at a given attitude
    # or without a magnetometer: the first it has), the fit's when the offset moves; the
    # dip the field's at the start, the first reading's after a start without a
    # magnetometer (whose field is N's x axis, dip 0), the corrected reading's when the
    # offset moves by more than 15 %.
    first = ca.logic_and(mag_norm.prev <= 0, m.mag_ok)
    kept = ca.if_else(first, norm, mag_norm.prev)
    m.update(mag_norm, ca.if_else(relearn_norm, ca.sqrt(cal.b2), ca.if_else(cal.reverted, cal.held_norm, kept))
             if calibrate else kept)
    relearn = ca.logic_or(realign, ca.logic_and(first, mag_dip.prev == 0))
    m.update(mag_dip, ca.if_else(relearn, ca.dot(up_body, y_mag), mag_dip.prev))
    field_ok = ca.logic_and(ca.logic_and(ca.fabs(norm - mag_norm.now) < p["mag_norm_tol"] * mag_norm.now,
                                         ca.fabs(ca.dot(up_body, y_mag) - mag_dip.now) < p["mag_dip_tol"]),
                            m.mag_ok)
    acc_weight = time_weight(m.dt, p["tau_acc"])
    acc_weight = acc_weight + (time_weight(m.dt, p["start_tau_acc"]) - acc_weight) * ramp
    # The heading correction is that of the time since the last magnetometer sample,
    # Δt_m (DESIGN §13): (e^(Δt_m/τ) − 1)/4, accumulated sample by sample from the
    # weight of each Δt, W_m ← W_m (1 + 4 W) + W, capped as time_weight caps it.
    w_dt = time_weight(m.dt, p["tau_mag"])
    head_weight = smin(head_w.prev * (1 + 4 * w_dt) + w_dt, HEAD_WEIGHT_CAP)
    m.update(head_w, ca.if_else(m.mag_ok, 0, head_weight))

    # ------------------------------------------------------------------ the terms of eq. 19
    g0 = ca.norm_2(m.gravity)
    tilt_a = a.x if joint else ca.SX.zeros(3)
    m.term("acc", (rotate_to_body(q.x, tilt_a - m.gravity) - y_acc) / g0,
           weight=ca.if_else(realign, REALIGN_WEIGHT[0], acc_weight), gate=acc_ok)
    m.term("mag", rotate_to_body(q.x, m.field) - y_mag,
           weight=ca.if_else(realign, REALIGN_WEIGHT[1], p["w_mag"] ** 2 * acc_weight),
           gate=ca.logic_and(ca.logic_or(ramp > 0, field_ok), m.mag_ok))
    north = y_mag - ca.dot(y_mag, up_body) * up_body  # the reading made horizontal with the predicted up
    m.term("head", ca.dot(rotate_to_body(q.x, m.east), unit_or_zero(north)),
           weight=head_weight, gate=ca.logic_and(ramp <= 0, field_ok))
    m.term("prior", q.hat - q.x)
    m.term("accel_prior", (a.hat - a.x) / g0, weight=p["p_a"] ** 2 if joint else 1)
    if velocity:  # its process, and its bound (docs/smoothing.md, "The velocity")
        m.term("velocity_prior", (v.hat - v.x) / (g0 * vel["vel_noise_time"]))
        m.term("velocity_bound", v.x / g0, weight=m.dt / vel["vel_bound_tau"])

    # ------------------------------------------------------------------ rest detector, bias observer
    alpha_rest = 1 - decay(m.dt, p["rest_lp_tau"])
    m.update(gyr_lp, gyr_lp.prev + alpha_rest * (m.gyr - gyr_lp.prev))
    m.update(acc_lp, acc_lp.prev + alpha_rest * (m.acc - acc_lp.prev))
    still = ca.logic_and(ca.logic_and(ca.sumsqr(m.gyr - gyr_lp.now) < p["rest_gyr_th"] ** 2,
                                      ca.sumsqr(m.acc - acc_lp.now) < p["rest_acc_th"] ** 2),
                         ca.sumsqr(gyr_lp.now) < p["bias_max"] ** 2)
    m.update(rest_t, ca.if_else(still, rest_t.prev + m.dt, 0))
    # A sample without a usable accelerometer or magnetometer, bridged by the gyro
    # (propagate): the history moves on, the clock runs, rest detection starts again;
    # an over-range gyro cannot bridge.
    m.bridge(time, time.prev + m.dt)
    m.bridge(rest_t, 0)
    m.bridge(head_w, head_weight)  # the time passes without a heading correction
    m.bridge(gate=gyro_ok)
    at_rest = ca.logic_and(p["rest_bias"] > 0.5, rest_t.now >= p["rest_time"])
    q_e = product(conjugate(q_prop), q.x)  # the correction (eq. 8), after the solve
    gain = ca.if_else(ramp > 0, 0, p["bias_gain"])  # the observer waits for the start-up ramp to end
    observed = decay(m.dt, p["bias_tau"]) * bias.prev - ca.copysign(2 * gain, q_e[0]) * q_e[1:4]
    m.update(bias, clamp(ca.if_else(at_rest, gyr_lp.now, observed), -p["bias_max"], p["bias_max"]))

    # ------------------------------------------------------------------ outputs
    m.output("linear", rotate_to_body(q.x, a.x), unit="m/s^2", columns=("lin_x", "lin_y", "lin_z"),
             doc="linear acceleration in the body frame, C(q) a")
    m.output("gravity", rotate_to_body(q.x, -m.gravity), unit="m/s^2", columns=("grav_x", "grav_y", "grav_z"),
             doc="gravity as the accelerometer senses it, in the body frame, -C(q) g")

    def hand_step(w):
        """The Gauss-Newton step of these terms derived by hand (``docs/estimator.md``,
        "Solvers"): the acceleration eliminated by a Schur complement, a 3×3 solve.
        ``w``: the terms' weights (acc, mag, head, prior, accel_prior)."""
        return closed_form_step(ca.vertcat(q.x, a.x), ca.vertcat(q.hat, a.hat), y_acc, y_mag, w[0], w[1], w[2],
                                w[4], int(joint), m.gravity, m.east, m.up, m.field)

    if closed_form:
        m.register_step(hand_step)
    # One step may stop: near the prediction the step is in the quadratic regime, which
    # the stopping rule assumes of a lone first step (problem.FIRST_STEP_PRIOR2); shown
    # against IPOPT on the scenarios and the BROAD trials (epahrs perf, tests/test_models.py).
    m.solver(min_steps=1)
    # The smoother holds the signals of a forward pass: the low-pass in N carries that
    # pass's attitude, so it takes the accelerometer as sampled; its time constants, the
    # best of a grid on BROAD (docs/smoothing.md). The magnetometer's offset and the
    # references that follow it are held at the forward pass's end, over the whole log
    # (the offset the whole log makes; no move, no re-alignment inside the log), and the
    # fit's moments start a second forward pass, which re-aligns the heading as it re-reads
    # the first sample (an uncalibrated start's heading is corrected from the first sample).
    # The smoother then solves the whole log again with a velocity (make(velocity=True)).
    fit = [s.name for s in m.signals if s.name.startswith("mag_fit_")]
    with_velocity = None if velocity else \
        (lambda: make(f"{name}_velocity", closed_form=False, joint=joint, calibrate=calibrate, velocity=True)[0])
    m.smoothing({"acc_lowpass_tau": math.inf, "tau_acc": 3.2, "tau_mag": 30.0},
                fit + ["mag_offset", "mag_norm", "mag_dip"] if calibrate else (), fit if calibrate else (),
                with_velocity)
    for preset_name, config in PRESETS.items():  # the defaults are the default preset
        if preset_name != "default" and config.joint_accel == joint:
            m.preset(preset_name, {par.name: getattr(config, par.name) for par in m.parameters
                                   if par.name not in {v[0] for v in VELOCITY_PARAMETERS}})
    return m, SimpleNamespace(**{k: v for k, v in locals().items()
                                 if k not in ("m", "name", "closed_form", "hand_step", "with_velocity", "preset_name",
                                              "config")})


model, _ = make()
#: The ``paper`` preset's model: the acceleration jointly with the tilt (eq. 19 as the
#: paper writes it). Its C is built apart from ``generated_c/`` (``codegen.build``).
paper_model, _ = make("epahrs_paper", joint=True)
#: The built-in without the magnetometer's online calibration, for a firmware whose
#: budget is tighter than the calibration's cost (``docs/performance.md``): ``epahrs
#: generate --model epahrs/models/default.py:lean_model``.
lean_model, _ = make("epahrs_lean", calibrate=False)


def model_of(config):
    """The built-in model a :class:`~epahrs.config.Config` runs: :data:`paper_model` for
    ``joint_accel``, else :data:`model`."""
    return paper_model if config.joint_accel else model


def params_of(config):
    """The parameters of a :class:`~epahrs.config.Config` as ``{name: value}``, those
    that differ from the model's defaults."""
    return {par.name: getattr(config, par.name) for par in model_of(config).parameters
            if getattr(config, par.name) != par.default}


def preset(name="default"):
    """The parameters of preset ``name`` (``epahrs.config.PRESETS``: the model's
    defaults and the presets of :func:`model_of` it) as ``{name: value}``."""
    if name == "default":
        return {par.name: par.default for par in model.parameters}
    return dict(model_of(PRESETS[name]).presets[name])
