"""The tests' reference: the estimation-prediction AHRS written out by hand (paper
§3-4), the formulation the built-in estimator had before it became the model file
``epahrs/models/default.py``. The tests hold the model file (its Python estimator and
its C, ``generated_c/``) to it; the package does not use it.

>>> from reference.estimator import Estimator
>>> est = Estimator("default", solver="embedded")
>>> est.init(acc=acc0, mag=mag0)                              # doctest: +SKIP
>>> q = est.update(gyr, acc, mag, dt)[0:4]                    # doctest: +SKIP

``solver="ipopt"`` solves eq. 19 with IPOPT at every sample (the reference);
``solver="embedded"`` runs the embedded solver (Gauss-Newton on the manifold until its
estimated error is below ``Config.solve_tol``), the kernels and the loop of the
generated C.
"""

from __future__ import annotations

import dataclasses
import math

import casadi as ca
import numpy as np

from epahrs.checks import check_dt, check_sample, check_vector, finite_with_unit
from epahrs.config import PRESETS, Config, preset
from epahrs.symbolic import initial
from epahrs.symbolic import quaternion as quat
from epahrs.symbolic.numeric import Numeric
from epahrs.symbolic.spline import history_length

from .problem import NX, embedded_solve, ipopt_solver
from .dynamics import (FIELD_NAMES, VECTOR_INDEX, constants_function, correct_function, inertial_function, initial_state, measure_function,
                       predict_function, propagate_function, runtime_vector, spline_function, state_layout,
                       uses_spline)

SOLVERS = ("ipopt", "embedded")


def _numeric(f):
    """``f`` called on numpy arrays as ``f(*args)`` is (its output, or a tuple of its
    outputs), through CasADi's buffers (``epahrs.symbolic.numeric``, which
    ``tests/test_numeric.py`` holds to CasADi's own call): the same values, without the
    0.5 ms of conversions a call."""
    num = Numeric(f)
    if f.n_out() == 1:
        return lambda *args: next(iter(num(*args).values()))
    return lambda *args: tuple(num(*args).values())


@dataclasses.dataclass
class RunResult:
    """Estimates of a batch run, one row per sample."""

    q: np.ndarray  #: (N, 4) estimated quaternion, body → N
    a: np.ndarray  #: (N, 3) estimated inertial acceleration in N, m/s²
    bias: np.ndarray  #: (N, 3) gyro bias estimate, rad/s
    xhat: np.ndarray  #: (N, 7) prediction [q̂, â] used at each sample
    iterations: np.ndarray  #: (N,) Gauss-Newton steps of the embedded solver (0: IPOPT or gyro bridge)


class Estimator:
    """Estimation-prediction AHRS: prediction, eq. 19 solved per sample, bias observer.

    Args:
        config: a :class:`Config` or a preset name (``"default"``, ``"scenarios"``,
            ``"paper"``).
        solver: ``"ipopt"`` (reference) or ``"embedded"`` (the solver of the C code).
        check_embedded: with ``solver="ipopt"``, also run the embedded solver on every
            sample's problem (same prediction, measurement and parameters) and keep
            the largest difference in ``max_embedded_diff``.
    """

    def __init__(self, config="default", solver="ipopt", check_embedded=False):
        if isinstance(config, str):
            config = preset(config)
        if not isinstance(config, Config):
            raise ValueError(f"config must be a Config or one of {sorted(PRESETS)}, got {config!r}")
        if solver not in SOLVERS:
            raise ValueError(f"solver must be one of {SOLVERS}, got {solver!r}")
        self.config = config
        self.solver = solver
        self.layout, self.state_size = state_layout(config.spline_n)
        self._predict = _numeric(predict_function(config.spline_n))
        self._spline = _numeric(spline_function(config.spline_n))
        self._measure = _numeric(measure_function(config.spline_n))
        self._correct = _numeric(correct_function(config.spline_n))
        self._constants = _numeric(constants_function())
        self._inertial = _numeric(inertial_function(config.spline_n))
        self._propagate = _numeric(propagate_function(config.spline_n))
        self._ipopt = ipopt_solver() if solver == "ipopt" else None
        self._check_embedded = bool(check_embedded and self._ipopt)
        self.state = None
        self.params = None
        self.prediction = None
        self.problem = None
        self.samples = 0
        self.ipopt_failures = 0
        self.max_embedded_diff = 0.0
        self.iterations = 0
        self.resets = 0

    # ----------------------------------------------------------------- set-up
    def init(self, q=None, acc=None, mag=None, gyr=None, a=None, bias=None, h=None):
        """Start the estimator.

        Args:
            q: initial quaternion (body → N); default: TRIAD from ``acc`` and ``mag``.
            acc, mag: a first accelerometer/magnetometer sample (needed when ``q``
                or the field's dip is not given).
            gyr: a first gyro sample (seeds the rest detector's low-pass).
            a: initial acceleration in N (default zero); bias: initial gyro bias.
            h: reference field in N (any norm); default: from ``config.mag_dip_deg``
                or the dip seen in ``acc``/``mag``.
        """
        cfg = self.config
        acc = None if acc is None else check_vector(acc, "acc", nonzero=True)
        mag = None if mag is None else check_vector(mag, "mag", nonzero=True)
        field_from_sample = h is None and cfg.mag_dip_deg is None
        if (q is None or field_from_sample) and (acc is None or mag is None):
            raise ValueError("init needs an acc and mag sample unless q and the field "
                             "(h or config.mag_dip_deg) are given")
        if h is not None:
            h = check_vector(h, "h", nonzero=True)
            h = h / np.linalg.norm(h)
        elif field_from_sample:
            h = initial.field_from_sample(acc, mag, cfg.up(), cfg.north())
        else:
            h = cfg.field(cfg.mag_dip_deg)
        if q is not None:
            q = check_vector(q, "q", size=4, nonzero=True)
            q = q / np.linalg.norm(q)
        else:
            q = initial.triad(acc, mag, h, cfg.up())
        a = np.zeros(3) if a is None else check_vector(a, "a")
        bias = np.zeros(3) if bias is None else check_vector(bias, "bias")
        gyr = bias if gyr is None else check_vector(gyr, "gyr")
        acc_lp = acc if acc is not None else quat.rotate_to_body(q, -cfg.gravity())
        mag_norm = 0.0 if mag is None else float(np.linalg.norm(mag))
        state = np.array(initial_state(cfg.spline_n, q, acc_lp, mag_norm)).ravel()
        layout = self.layout
        state[layout["hist"]] = np.tile(np.concatenate([q, a]), history_length(cfg.spline_n))
        state[layout["bias"]], state[layout["gyr_lp"]] = bias, gyr
        self.state = state
        x0 = np.concatenate([q, a])
        self.params = runtime_vector(cfg, h)
        self.prediction = x0.copy()
        self.samples = 0
        self.ipopt_failures = 0
        self.max_embedded_diff = 0.0
        self.iterations = 0
        self.resets = 0
        return self

    # ----------------------------------------------------------------- update
    def update(self, gyr, acc, mag, dt):
        """Process one sample; returns the estimate ``x = [q, a]``.

        Raises ``ValueError`` naming the sample and the field for non-finite or
        zero vectors, ``dt <= 0`` or a ``dt`` over which the gyro turns more than
        :data:`MAX_TURN`, and for a result that is not finite or not unit-norm; the
        state is then left exactly as it was. A saturated accelerometer
        (``Config.acc_range``) is left out of the solve; a gyro over-range
        (``Config.gyr_range``) is left out of the prediction and starts the start-up
        schedule again, which re-initialises the estimate from ``acc`` and ``mag``
        (counted in ``resets``).
        """
        if self.state is None:
            raise RuntimeError("call init() before update()")
        k = self.samples
        gyr, acc, mag, dt = check_sample(gyr, acc, mag, dt, k)
        restart = not self._gyro_in_range(gyr)
        c = self._constants(dt, self.params)
        xhat, q_prop, y, w, k_step, time, mag_norm = self._prediction(gyr, acc, mag, dt, c)
        acc_n = self.state[self.layout["acc_n"]]
        if math.isfinite(self.config.acc_lowpass_tau):  # as epahrs.c: the inertial low-pass
            y_acc, acc_n = self._inertial(self.state, q_prop, acc, time, c, self.params)
            y = np.concatenate([np.array(y_acc).ravel(), np.array(y).ravel()[3:]])
        w = np.array(w, dtype=float).ravel()
        if self.solver == "embedded":
            x, self.iterations = embedded_solve(xhat, y, w, k_step)
        else:
            x = np.array(self.solve_ipopt(xhat, y, w)).ravel()
            self.iterations = 0
            if self._check_embedded:
                diff = float(np.abs(embedded_solve(xhat, y, w, k_step)[0] - x).max())
                self.max_embedded_diff = max(self.max_embedded_diff, diff)
        state = self._correct(self.state, x, q_prop, acc_n, time, gyr, acc, mag_norm, dt, c, self.params)
        self.state = self._accept(state, k)
        self.prediction = np.array(xhat, dtype=float).ravel()
        self.problem = w
        self.resets += restart
        self.samples += 1
        return self.estimate

    def _prediction(self, gyr, acc, mag, dt, c):
        """``(x̂, q_prop, y, w, k, time, |b_M|)`` of a sample, by the kernels in the
        order epahrs.c runs them: predict, spline (unless the prediction is the gyro's),
        measure; ``c`` the per-dt constants."""
        x_gyro, time = self._predict(self.state, gyr, dt, c, self.params)
        x_gyro = np.array(x_gyro).ravel()
        xhat = (np.array(self._spline(self.state, x_gyro, self.params)).ravel() if uses_spline(self.params)
                else x_gyro.copy())
        if not self.config.joint_accel:  # the acceleration apart: the accelerometer less gravity in N
            xhat[4:7] = quat.rotate_to_nav(x_gyro[0:4], acc) + self.config.gravity()
        y, w, k, mag_norm = self._measure(self.state, xhat, time, acc, mag, c, self.params)
        return xhat, x_gyro[0:4], y, w, k, time, mag_norm

    def propagate(self, gyr, dt):
        """Bridge a sample whose accelerometer or magnetometer is unusable with the
        gyro alone (``propagate_function``); same checks as :meth:`update`."""
        if self.state is None:
            raise RuntimeError("call init() before propagate()")
        gyr = check_vector(gyr, "gyr", self.samples)
        if not self._gyro_in_range(gyr):
            raise ValueError(f"sample {self.samples}: gyr is over range (|component| >= {self.config.gyr_range:g} rad/s)")
        dt = check_dt(dt, self.samples, gyr)
        self.state = self._accept(self._propagate(self.state, gyr, dt, self.params), self.samples)
        self.prediction = self.estimate
        self.iterations = 0
        self.samples += 1
        return self.estimate

    def _accept(self, state, k):
        state = np.array(state, dtype=float).ravel()
        end = self.layout["hist"].stop  # the last estimate's quaternion, as the C checks
        if not finite_with_unit(state, slice(end - NX, end - NX + 4)):
            raise ValueError(f"sample {k}: non-finite or invalid result; the state is unchanged")
        return state

    def _gyro_in_range(self, gyr):
        return bool(np.all(np.abs(gyr) < self.config.gyr_range))

    def solve_ipopt(self, xhat, y, p):
        """The reference solve of eq. 19 at one sample (problem vector ``p``), started at ``x̂``."""
        sol = self._ipopt(x0=xhat, p=ca.vertcat(xhat, y, p), lbg=0, ubg=0)
        if not self._ipopt.stats()["success"]:
            self.ipopt_failures += 1
        return sol["x"]

    def run(self, gyr, acc, mag, dt, progress=None):
        """Process a batch (arrays of N rows; ``dt`` a scalar or N values).

        The estimator must have been started with :meth:`init`. ``progress`` is an
        optional callable taking the number of samples done (called every 100).
        """
        gyr, acc, mag = (np.asarray(v, dtype=float) for v in (gyr, acc, mag))
        n = len(gyr)
        for name, arr in (("gyr", gyr), ("acc", acc), ("mag", mag)):
            if arr.ndim != 2 or arr.shape != (n, 3):
                raise ValueError(f"{name} must be an (N, 3) array with N = {n}, got {arr.shape}")
        dts = np.broadcast_to(np.asarray(dt, dtype=float), (n,))
        out = RunResult(np.empty((n, 4)), np.empty((n, 3)), np.empty((n, 3)), np.empty((n, NX)),
                        np.zeros(n, dtype=int))
        for i in range(n):
            x = self.update(gyr[i], acc[i], mag[i], dts[i])
            out.q[i], out.a[i], out.bias[i], out.xhat[i] = x[0:4], x[4:7], self.bias, self.prediction
            out.iterations[i] = self.iterations
            if progress is not None and (i + 1) % 100 == 0:
                progress(i + 1)
        return out

    # ---------------------------------------------------------------- getters
    @property
    def estimate(self):
        """Current estimate ``x = [q, a]``."""
        return self.state[self.layout["hist"]][-NX:].copy()

    @property
    def quaternion(self):
        return self.estimate[0:4]

    @property
    def acceleration(self):
        return self.estimate[4:7]

    @property
    def bias(self):
        return self.state[self.layout["bias"]].copy()

    def signal(self, name):
        """Entry ``name`` of the state (``dynamics.state_layout``: the model's signals)."""
        return self.state[self.layout[name]].copy()

    @property
    def reference_field(self):
        """Unit reference magnetic field ``h_M`` in N in use."""
        return self.params[[VECTOR_INDEX[n] for n in FIELD_NAMES]].copy()

    @property
    def euler(self):
        """ZYX Euler angles (roll, pitch, yaw) in rad."""
        return quat.to_euler(self.quaternion)
