"""Prediction (paper §4), bias observer and the whole update as CasADi Functions.

Estimator state, one flat vector (``state_layout`` gives the slices)::

    hist   7m   the last m estimates x = [q, a], oldest first (the last is x_k); m the
                ones the spline's extrapolation weighs (:func:`history_length`)
    bias   3    gyro bias estimate υ, rad/s
    gyr_lp 3    low-passed gyro (rest detection)
    acc_lp 3    low-passed accelerometer (rest detection)
    rest_t 1    s, time the sensor has been still
    time   1    s, time since init (drives the start-up gain schedule)
    mag_norm 1  norm of the first magnetometer sample (0: take the next one)
    acc_n  3    accelerometer low-passed in N (when acc_lowpass_tau is finite)

One update is ``predict`` (the gyro; then ``spline`` unless the prediction is the gyro's)
→ ``measure`` → solve eq. 19 (IPOPT, or the embedded solver's loop over
``problem.solve_step_function``) → ``correct``. These are the tests' reference estimator's
(``reference/estimator.py``), which the tests hold the model file
``epahrs/models/default.py`` (whose library is ``generated_c/``) to.
"""

from __future__ import annotations

import functools

import casadi as ca
import numpy as np

from epahrs.parameters import PARAMETERS
from epahrs.symbolic.problem import step_constants
from epahrs.symbolic.quaternion import (EXP_HALVINGS, conjugate, exp, normalize, product, rotate_to_body, rotate_to_nav,
                                        rotate_unit_to_body)
from epahrs.symbolic.scalar import clamp, exp_neg, inverse_norm, smax
from epahrs.symbolic.scalar import time_weight as weight
from epahrs.symbolic.scalar import within_range
from epahrs.symbolic.spline import extrapolation_coefficients, history_length

from .problem import NX, frame_axes

#: The runtime parameters (those the update takes), in the order of the runtime vector,
#: and ``joint_accel`` (the built-in's choice of model: here a number like the others).
RUNTIME = tuple(p for p in PARAMETERS if p.runtime or p.name == "joint_accel")
#: The runtime vector: the runtime parameters, then the unit reference field ``h``.
FIELD_NAMES = ("h_x", "h_y", "h_z")
VECTOR_NAMES = tuple(p.name for p in RUNTIME) + FIELD_NAMES
VECTOR_INDEX = {name: i for i, name in enumerate(VECTOR_NAMES)}
NP = len(VECTOR_NAMES)  #: size of the runtime parameter vector


def runtime_vector(config, h):
    """The runtime vector of a :class:`~epahrs.config.Config` and a unit field ``h``
    (:data:`VECTOR_NAMES`: the runtime parameters as numbers, then ``h``)."""
    h = np.asarray(h, dtype=float).ravel()
    if h.shape != (3,) or not np.all(np.isfinite(h)):
        raise ValueError(f"h must be 3 finite components, got {h.tolist()}")
    return np.array([p.number(getattr(config, p.name)) for p in RUNTIME] + list(h), dtype=float)


def param(p, name):
    """Entry ``name`` of the runtime parameter vector ``p`` (``parameters.VECTOR_NAMES``)."""
    return p[VECTOR_INDEX[name]]


def frame_vectors(p):
    """``(g, n)``: gravity and the unit north of N for the runtime vector's ``frame``
    (0: NED, ``g = [0, 0, g0]``, ``n = [1, 0, 0]``; 1: ENU, ``g = [0, 0, −g0]``,
    ``n = [0, 1, 0]``), by arithmetic on the index."""
    e = param(p, "frame")
    return ca.vertcat(0, 0, param(p, "g0") * (1 - 2 * e)), ca.vertcat(1 - e, e, 0)


def field_vector(p):
    """The unit reference field ``h`` the runtime vector carries."""
    return ca.vertcat(param(p, "h_x"), param(p, "h_y"), param(p, "h_z"))


def state_layout(n):
    """Slices of the state vector for spline length ``n``, and its size."""
    sizes = [("hist", NX * history_length(n)), ("bias", 3), ("gyr_lp", 3), ("acc_lp", 3), ("rest_t", 1),
             ("time", 1), ("mag_norm", 1), ("acc_n", 3)]
    out, start = {}, 0
    for name, size in sizes:
        out[name] = slice(start, start + size)
        start += size
    return out, start


def _inputs(n):
    layout, ns = state_layout(n)
    s = ca.SX.sym("state", ns)
    return layout, s, ca.SX.sym("gyr", 3), ca.SX.sym("acc", 3), ca.SX.sym("mag", 3), ca.SX.sym("dt"), ca.SX.sym("p", NP)


#: The time constants whose per-sample decays ``e^(−Δt/τ)`` the update takes.
DECAYS = ("accel_tau", "acc_lowpass_tau", "bias_tau", "rest_lp_tau")

#: The time constants of eq. 19's corrections and the per-sample weights they give
#: (:func:`weight`).
WEIGHTS = (("acc_weight", "tau_acc"), ("start_acc_weight", "start_tau_acc"), ("head_weight", "tau_mag"))

#: What the update needs that depends only on ``Δt`` and the config (:func:`constants`),
#: in order: the C update computes them (``epahrs_kernel_constants``) only when ``Δt``
#: changes, so a ``Δt`` that changes at every sample costs this kernel at every sample.
CONSTANTS = tuple(f"decay_{name}" for name in DECAYS) + tuple(name for name, _ in WEIGHTS) + (
    "up_x", "up_y", "up_z", "east_x", "east_y", "east_z", "sin_dip_ref", "inv_start_time", "inv_g2")


def constants(dt, p):
    """:data:`CONSTANTS`: the decays ``e^(−Δt/τ)`` of :data:`DECAYS`; the weights of
    :data:`WEIGHTS`; the up axis ``u = −g/|g|`` and east axis ``n × u`` of N
    (:func:`frame_vectors`); ``sin(dip)`` of the reference field, ``−⟨h, u⟩/|h|``;
    ``1/T_start`` (of the start-up ramp) and ``1/|g|²``."""
    (up, east, inv_g2), h = frame_axes(*frame_vectors(p)), field_vector(p)
    return ca.vertcat(*[exp_neg(dt / param(p, name)) for name in DECAYS],
                      *[weight(dt, param(p, tau)) for _, tau in WEIGHTS], up, east,
                      -ca.dot(h, up) / ca.norm_2(h), 1 / smax(param(p, "start_time"), 1e-12), inv_g2)


def constant(c, name, size=1):
    """Entry ``name`` of the constants vector ``c`` (``size`` entries from it)."""
    i = CONSTANTS.index(name)
    return c[i] if size == 1 else c[i:i + size]


def _gyro_step(layout, n, s, gyr, dt, p, accel_decay, real):
    """``(q_prop, a_held)``: the last attitude propagated with the bias-corrected gyro
    (eq. 9, exact step ``q ⊗ exp(½ ω Δt)``, its series for the precision ``real``, unit
    to rounding; an over-range gyro is not used) and the last acceleration held and
    decayed by ``accel_decay``."""
    hist = ca.reshape(s[layout["hist"]], NX, history_length(n))
    # The gate is a product by the 0/1 test, on one scalar: CasADi carries an if_else
    # through every product it meets, here every term of the series.
    half_dt = gyro_ok(gyr, p) * (0.5 * dt)
    q_prop = product(hist[0:4, -1], exp(gyr - s[layout["bias"]], half_dt, EXP_HALVINGS[real]))
    return q_prop, accel_decay * hist[4:7, -1]


def spline_blend(layout, n, s, x_gyro, p):
    """The prediction ``x̂`` with the natural spline's extrapolation (a fixed FIR over
    the last estimates, paper §4) blended into the gyro's ``x_gyro = [q_prop, â_held]``:
    the whole state for ``prediction = spline``, the acceleration alone for
    ``gyro+spline``; ``q̂`` renormalised. The update runs it only then: for ``gyro``,
    ``x̂ = x_gyro``."""
    hist = ca.reshape(s[layout["hist"]], NX, history_length(n))
    spline = hist @ ca.DM(extrapolation_coefficients(n)[n - history_length(n):])
    q_prop, a_held = x_gyro[0:4], x_gyro[4:7]
    prediction = param(p, "prediction")  # 0: gyro, 1: spline, 2: gyro+spline
    q_hat = normalize(q_prop + (prediction == 1) * (spline[0:4] - q_prop))
    return ca.vertcat(q_hat, a_held + (prediction >= 1) * (spline[4:7] - a_held))


def uses_spline(p):
    """The update blends the spline in (:func:`spline_blend`) for this ``p``: the
    prediction is not ``gyro``."""
    return param(p, "prediction") != 0


def _measure(layout, s, xhat, time, acc, mag, c, p):
    q_hat = xhat[0:4]
    acc_ok = within_range(acc, param(p, "acc_range"))
    inv_norm = inverse_norm(mag)
    # The accelerometer as sampled: with acc_lowpass_tau finite, inertial_function replaces it.
    y = ca.vertcat(acc, mag * inv_norm)
    norm = ca.sumsqr(mag) * inv_norm
    w = problem_vector(p, time, c, field_plausible(layout, s, q_hat, y[3:6], norm, p, c), acc_ok)
    k = step_constants(xhat, y, w, (constant(c, "up_x", 3), constant(c, "east_x", 3), constant(c, "inv_g2")))
    return y, w, k, norm


def gyro_ok(gyr, p):
    """The gyro sample inside its full scale ``gyr_range``."""
    return within_range(gyr, param(p, "gyr_range"))


def elapsed(layout, s, gyr, p):
    """Time since the start, for the start-up schedule. A gyro over-range starts it
    again: after one the propagated attitude is lost, and the schedule's high gain
    (with the gyro left out, see :func:`_gyro_step`) re-initialises the estimate from
    the vector measurements within a few samples, from any attitude."""
    return ca.if_else(gyro_ok(gyr, p), s[layout["time"]], 0)


def inertial_lowpass(layout, s, q_prop, acc, p, time, c):
    """``(y_A, acc_n)``: the accelerometer taken to N with the propagated attitude and
    low-passed there (``acc_lowpass_tau`` finite; an extension after VQF), and back in the
    body frame, the measurement of eq. 19: translational acceleration averages out in
    N, gravity does not. Follows the sample itself during the start-up ramp; a
    saturated sample leaves the low-pass as it was."""
    ramp = startup_ramp(p, time, constant(c, "inv_start_time"))
    alpha = ca.if_else(ca.logic_or(ramp > 0, time <= 0), 1, 1 - constant(c, "decay_acc_lowpass_tau"))
    held = s[layout["acc_n"]]
    acc_n = ca.if_else(within_range(acc, param(p, "acc_range")), held + alpha * (rotate_to_nav(q_prop, acc) - held),
                       held)
    return rotate_to_body(q_prop, acc_n), acc_n


def reference_norm(layout, s, norm):
    """The reference field norm: the first sample's, or ``norm`` if none yet."""
    return ca.if_else(s[layout["mag_norm"]] > 0, s[layout["mag_norm"]], norm)


def field_plausible(layout, s, q_hat, y_mag, norm, p, c):
    """Magnetic disturbance check (docs/estimator.md, "The per-sample problem"): the field's norm ``norm`` within
    ``mag_norm_tol`` (relative) of the first sample's, and ``sin(dip)`` of its direction
    ``y_mag`` (with the predicted up) within ``mag_dip_tol`` of the reference field's."""
    sin_dip = -ca.dot(rotate_unit_to_body(q_hat, constant(c, "up_x", 3)), y_mag)
    sin_dip_ref = constant(c, "sin_dip_ref")
    ref = reference_norm(layout, s, norm)  # > 0: a product, not a division
    return ca.logic_and(ca.fabs(norm - ref) < param(p, "mag_norm_tol") * ref,
                        ca.fabs(sin_dip - sin_dip_ref) < param(p, "mag_dip_tol"))


def startup_ramp(p, time, inv_start_time):
    """1 at init, falling linearly to 0 at ``start_time`` (always 0 when it is 0);
    ``inv_start_time`` from :func:`constants`."""
    return ca.if_else(param(p, "start_time") > 0, smax(0, 1 - time * inv_start_time), 0)


def problem_vector(p, time, c, field_ok=1, acc_ok=1):
    """The problem vector ``w`` of eq. 19 at this sample (``problem.PROBLEM_NAMES``):
    the weights on the start-up schedule (an extension of the paper),
    ``A = A_τ + (A_start − A_τ) · max(0, 1 − t/T_start)``, a high gain while the
    estimate converges from an arbitrary start, then the nominal one; ``M = w_mag² A``;
    no heading-only term ``H`` until the ramp ends. After it, the magnetometer terms
    are off while the field is implausible (``field_ok`` false); the accelerometer term
    is off for a saturated sample (``acc_ok`` false). Then ``P``, the frame and field,
    the solver's tolerance and step limit, and ``c``: with ``joint_accel`` the
    acceleration is estimated jointly with the tilt (``c = 1``, ``P = p_a²``), else apart
    (``c = 0``, ``P = 1``: held at its prediction, the accelerometer less gravity in N)."""
    joint = param(p, "joint_accel")
    ramp = startup_ramp(p, time, constant(c, "inv_start_time"))
    use_mag = ca.logic_or(ramp > 0, field_ok)
    nominal = constant(c, "acc_weight")
    acc = nominal + (constant(c, "start_acc_weight") - nominal) * ramp
    return ca.vertcat(
        ca.if_else(acc_ok, acc, 0),
        ca.if_else(use_mag, param(p, "w_mag") ** 2 * acc, 0),
        # Heading-only term off during start-up: alone, the vector terms form a
        # Wahba problem, whose only local minimum is the global one.
        ca.if_else(ca.logic_and(ramp <= 0, field_ok), constant(c, "head_weight"), 0),
        ca.if_else(joint, param(p, "p_a") ** 2, 1), frame_vectors(p)[0], constant(c, "east_x", 3), field_vector(p),
        param(p, "solve_tol"), param(p, "solve_max_iter"), joint)


@functools.lru_cache(maxsize=None)
def nominal_problem_function():
    """``w = nominal_problem(dt, p)``: the problem vector of eq. 19 after the start-up
    ramp, every sensor usable (:func:`problem_vector`): the per-sample problem a
    config poses at a sample period ``dt``."""
    dt, p = ca.SX.sym("dt"), ca.SX.sym("p", NP)
    c = constants(dt, p)
    w = problem_vector(p, param(p, "start_time"), c)
    return ca.Function("epahrs_nominal_problem", [dt, p], [w], ["dt", "p"], ["w"])


def _correct(layout, n, s, x_new, q_prop, acc_n, time, gyr, acc, mag_norm, dt, c, p):
    hist = s[layout["hist"]]
    bias = s[layout["bias"]]
    # Bias observer (docs/estimator.md, "Prediction and bias"): the correction q_e = q̄_prop ⊗ q̃ (eq. 8) drives an
    # integrator, with the Gauss-Markov decay of eq. 16.
    # Its rotation vector 2 vec(q_e) (sign of q_e0 taken positive), times the gain: the
    # scalars multiplied first, the sign by copysign (a sign-bit operation in C). The
    # observer waits for the start-up ramp to end: large corrections of the initial
    # convergence are not gyro bias.
    q_e = product(conjugate(q_prop), x_new[0:4])
    gain = ca.if_else(startup_ramp(p, time, constant(c, "inv_start_time")) > 0, 0, param(p, "bias_gain"))
    bias_obs = constant(c, "decay_bias_tau") * bias - ca.copysign(2 * gain, q_e[0]) * q_e[1:4]
    # Rest detection: gyro and accelerometer close to their low-pass
    # for rest_time seconds, and a plausible bias: then the bias is the low-pass.
    # Either estimate is clamped to the plausible range ±bias_max per axis.
    alpha = 1 - constant(c, "decay_rest_lp_tau")
    gyr_lp = s[layout["gyr_lp"]] + alpha * (gyr - s[layout["gyr_lp"]])
    acc_lp = s[layout["acc_lp"]] + alpha * (acc - s[layout["acc_lp"]])
    still = ca.logic_and(
        ca.logic_and(
            ca.sumsqr(gyr - gyr_lp) < param(p, "rest_gyr_th") ** 2,
            ca.sumsqr(acc - acc_lp) < param(p, "rest_acc_th") ** 2,
        ),
        ca.sumsqr(gyr_lp) < param(p, "bias_max") ** 2,
    )
    rest_t = ca.if_else(still, s[layout["rest_t"]] + dt, 0)
    at_rest = ca.logic_and(param(p, "rest_bias") > 0.5, rest_t >= param(p, "rest_time"))
    bias_max = param(p, "bias_max")
    bias_new = clamp(ca.if_else(at_rest, gyr_lp, bias_obs), -bias_max, bias_max)
    return ca.vertcat(hist[NX:], x_new, bias_new, gyr_lp, acc_lp, rest_t, time + dt,
                      reference_norm(layout, s, mag_norm), acc_n)


@functools.lru_cache(maxsize=None)
def predict_function(n, real="double"):
    """``(x_gyro, time) = predict(state, gyr, dt, c, p)``: the prediction from the
    gyro, ``[q_prop, â]``: the last attitude propagated (eq. 9, unit to rounding) and
    the last acceleration held and decayed; the prediction ``x̂`` of eq. 19 when the
    spline is not used (else :func:`spline_function`). And the start-up schedule's
    clock (:func:`elapsed`, which shares the gyro step's range test).
    ``c`` from :func:`constants_function`; ``real``: the precision the kinematic
    series is truncated for (``quaternion.EXP_HALVINGS``: the float C kernels take
    ``"float"``, Python and the double C ``"double"``)."""
    layout, s, gyr, _, _, dt, p = _inputs(n)
    c = ca.SX.sym("c", len(CONSTANTS))
    q_prop, a_held = _gyro_step(layout, n, s, gyr, dt, p, constant(c, "decay_accel_tau"), real)
    return ca.Function("epahrs_kernel_predict", [s, gyr, dt, c, p],
                       [ca.vertcat(q_prop, a_held), elapsed(layout, s, gyr, p)],
                       ["state", "gyr", "dt", "c", "p"], ["x_gyro", "time"], {"cse": True})


@functools.lru_cache(maxsize=None)
def spline_function(n):
    """``x̂ = spline(state, x_gyro, p)``: :func:`spline_blend`, which the update runs
    only when :func:`uses_spline`."""
    layout, s, _, _, _, _, p = _inputs(n)
    x_gyro = ca.SX.sym("x_gyro", NX)
    return ca.Function("epahrs_kernel_spline", [s, x_gyro, p], [spline_blend(layout, n, s, x_gyro, p)],
                       ["state", "x_gyro", "p"], ["xhat"], {"cse": True})


@functools.lru_cache(maxsize=None)
def measure_function(n):
    """``(y, w, k, |b_M|) = measure(state, x̂, time, acc, mag, c, p)``: the
    measurement ``y`` of eq. 19 (with ``acc_lowpass_tau`` finite :func:`inertial_function`
    then replaces its accelerometer part), the problem vector ``w`` every solver of
    eq. 19 takes (:func:`problem_vector`), the solver step's constants
    (``problem.step_constants`` of it), and for ``correct`` the field's norm; ``time``
    from :func:`predict_function`."""
    layout, s, _, acc, mag, _, p = _inputs(n)
    xhat, time, c = ca.SX.sym("xhat", NX), ca.SX.sym("time"), ca.SX.sym("c", len(CONSTANTS))
    return ca.Function(
        "epahrs_kernel_measure", [s, xhat, time, acc, mag, c, p], list(_measure(layout, s, xhat, time, acc, mag, c, p)),
        ["state", "xhat", "time", "acc", "mag", "c", "p"], ["y", "w", "k", "mag_norm"], {"cse": True},
    )


@functools.lru_cache(maxsize=None)
def inertial_function(n):
    """``(y_A, acc_n) = inertial(state, q_prop, acc, time, c, p)``:
    :func:`inertial_lowpass`, which the update runs only with ``acc_lowpass_tau`` finite (else
    ``y_A`` is the sample and ``acc_n`` stays as it is)."""
    layout, s, _, acc, _, _, p = _inputs(n)
    q_prop, time, c = ca.SX.sym("q_prop", 4), ca.SX.sym("time"), ca.SX.sym("c", len(CONSTANTS))
    return ca.Function("epahrs_kernel_inertial", [s, q_prop, acc, time, c, p],
                       list(inertial_lowpass(layout, s, q_prop, acc, p, time, c)),
                       ["state", "q_prop", "acc", "time", "c", "p"], ["y_acc", "acc_n"], {"cse": True})


@functools.lru_cache(maxsize=None)
def constants_function():
    """``c = constants(dt, p)``: :func:`constants` (in C: ``epahrs_kernel_constants``,
    called only when ``dt`` changes)."""
    dt, p = ca.SX.sym("dt"), ca.SX.sym("p", NP)
    return ca.Function("epahrs_kernel_constants", [dt, p], [constants(dt, p)], ["dt", "p"], ["c"], {"cse": True})


@functools.lru_cache(maxsize=None)
def correct_function(n):
    """``state⁺ = correct(state, x̃, q_prop, acc_n, time, gyr, acc, |b_M|, dt, c, p)``:
    the solution ``x̃`` into the history, the bias observer and the rest detector
    (``time`` and the field's norm from ``predict``)."""
    layout, s, gyr, acc, _, dt, p = _inputs(n)
    x_new, q_prop, acc_n = ca.SX.sym("x", NX), ca.SX.sym("q_prop", 4), ca.SX.sym("acc_n", 3)
    time, mag_norm, c = ca.SX.sym("time"), ca.SX.sym("mag_norm"), ca.SX.sym("c", len(CONSTANTS))
    out = _correct(layout, n, s, x_new, q_prop, acc_n, time, gyr, acc, mag_norm, dt, c, p)
    return ca.Function(
        "epahrs_kernel_correct", [s, x_new, q_prop, acc_n, time, gyr, acc, mag_norm, dt, c, p], [out],
        ["state", "x", "q_prop", "acc_n", "time", "gyr", "acc", "mag_norm", "dt", "c", "p"], ["state_next"],
        {"cse": True},
    )


def initial_state(n, q, acc_lp, mag_norm=0):
    """State right after ``init``: the history filled with ``[q, 0]``, zero bias,
    low-passes at (0, ``acc_lp``), timers at zero, the reference field norm."""
    x0 = ca.vertcat(q, ca.DM.zeros(3))
    return ca.vertcat(ca.repmat(x0, history_length(n), 1), ca.DM.zeros(6), acc_lp, ca.DM.zeros(2), mag_norm,
                      ca.DM.zeros(3))


@functools.lru_cache(maxsize=None)
def propagate_function(n, real="double"):
    """``state⁺ = propagate(state, gyr, dt, p)``: a sample whose accelerometer or
    magnetometer is unusable, bridged by the gyro alone: the attitude by the
    kinematic step (eq. 9), the acceleration held and decayed, the rest detector
    reset, everything else kept; ``real`` as in :func:`predict_function`."""
    layout, s, gyr, _, _, dt, p = _inputs(n)
    q_prop, a_held = _gyro_step(layout, n, s, gyr, dt, p, exp_neg(dt / param(p, "accel_tau")), real)
    x_new = ca.vertcat(normalize(q_prop), a_held)
    out = ca.vertcat(s[layout["hist"]][NX:], x_new, s[layout["hist"].stop:layout["rest_t"].start], 0,
                     s[layout["time"]] + dt, s[layout["time"].stop:])
    return ca.Function("epahrs_kernel_propagate", [s, gyr, dt, p], [out], ["state", "gyr", "dt", "p"],
                       ["state_next"])
