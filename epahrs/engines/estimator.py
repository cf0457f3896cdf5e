"""A model's estimator in Python: the same update as its generated C.

>>> est = ModelEstimator(model, solver="embedded")          # doctest: +SKIP
>>> est.init(acc=acc0, mag=mag0)                             # doctest: +SKIP
>>> x = est.update(gyr, acc, mag, dt)                        # doctest: +SKIP
>>> est.block("b")                                           # doctest: +SKIP

One update (DESIGN §12): ``predict`` → ``weights`` (and the signals whose rules run
before the solve) → solve (IPOPT, or the embedded Gauss-Newton loop over ``step`` with
the stopping rule of ``problem.iterate``) → ``correct`` (the signals that read the
solution) → the estimate, refused (state unchanged) unless finite with a unit
quaternion.
"""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np

from ..checks import check_dt, check_sample, check_vector, finite_with_unit, reading
from ..symbolic.problem import IPOPT_OPTIONS, iterate
from ..toolkit.derive import why_singular
from .smoother import smooth_pass

SOLVERS = ("ipopt", "embedded")


def ipopt_solver(built):
    """The model's IPOPT reference, ``min objective`` over ``x`` under ``qᵀq = 1``:
    ``(solver, names)``, its parameters the objective's other inputs stacked in the
    order of ``names`` (``xhat``, ``x_prev``, ``s_prev``, ``s``, ``derive.SAMPLE``,
    ``w``)."""
    model = built.model
    obj = built["objective"]
    names = [n for n in obj.name_in() if n != "x"]
    x = ca.SX.sym("x", built.nx)
    data = {n: ca.SX.sym(n, obj.size1_in(n)) for n in names}
    q = x[model.slices()[model.quaternion_block.name]]
    nlp = {"x": x, "p": ca.vertcat(*data.values()), "f": obj(x=x, **data)["f"], "g": ca.sumsqr(q) - 1}
    return ca.nlpsol(f"{model.name}_ipopt", "ipopt", nlp, IPOPT_OPTIONS), names


@dataclasses.dataclass
class Run:
    """The estimates of N samples, one row per sample, by name: ``run["q"]``, a block,
    a signal or an output (``blocks``, ``signals``, ``outputs``); ``x`` every block stacked; ``prediction`` the
    prediction each sample started from (the Python engines; ``None`` from the C);
    ``iterations`` the Gauss-Newton steps (0: IPOPT or a bridged sample)."""

    x: np.ndarray
    blocks: dict
    signals: dict
    prediction: np.ndarray | None
    iterations: np.ndarray
    outputs: dict = dataclasses.field(default_factory=dict)

    def __getitem__(self, name):
        for found in (self.blocks, self.signals, self.outputs):
            if name in found:
                return found[name]
        raise KeyError(f"no block, signal or output {name!r}: "
                       f"{sorted(self.blocks) + sorted(self.signals) + sorted(self.outputs)}")


def run_updates(est, gyr, acc, mag, dt, progress=None):
    """N calls of ``est.update`` (``dt`` a scalar or N values): a :class:`Run`;
    ``progress(k)`` every 100 samples. Python's and the C's ``run``."""
    gyr, acc, mag = (np.asarray(v, dtype=float) for v in (gyr, acc, mag))
    n = len(gyr)
    for name, arr in (("gyr", gyr), ("acc", acc), ("mag", mag)):
        if arr.shape != (n, 3):
            raise ValueError(f"{name} must be an (N, 3) array with N = {n}, got {arr.shape}")
    dts = np.broadcast_to(np.asarray(dt, dtype=float), (n,))
    model = est.model
    x, iterations = np.empty((n, model.nx)), np.zeros(n, dtype=int)
    signals = {g.name: np.empty((n, g.size)) for g in model.signals}
    prediction = np.empty((n, model.nx)) if hasattr(est, "prediction") else None
    for i in range(n):
        x[i] = est.update(gyr[i], acc[i], mag[i], dts[i])
        iterations[i] = est.iterations
        for name, rows in signals.items():
            rows[i] = est.signal(name)
        if prediction is not None:
            prediction[i] = est.prediction
        if progress is not None and (i + 1) % 100 == 0:
            progress(i + 1)
    blocks = {name: x[:, sl] for name, sl in model.slices().items()}
    return Run(x, blocks, signals, prediction, iterations, est.output_rows(x))


def rule_step(est, gyr, acc, mag, dt):
    """One sample by the rule of ``epahrs run``: ``(x, outcome)``, updated (0; ``mag`` a
    row of three NaN: without a magnetometer reading), else bridged by the gyro (1),
    else skipped (2: the estimate as it was; the next ``dt`` is from the last sample
    accepted)."""
    try:
        return est.update(gyr, acc, reading(mag), dt), 0
    except ValueError:
        try:
            return est.propagate(gyr, dt), 1
        except ValueError:
            return est.estimate, 2


def run_rule(est, t, gyr, acc, mag, progress=None, signals=()):
    """Samples 1… of a stream through a started estimator by the rule of ``epahrs run``
    (``engines.runs.run_started``, which adds the outputs): updated, else bridged by
    the gyro, else skipped; in C where the estimator has it (``CModel.run_log``).
    Returns ``(x, {signal: (N, size)}, outcome)``."""
    if hasattr(est, "run_log"):
        return est.run_log(t, gyr, acc, mag, progress, signals)
    n = len(t)
    x = np.empty((n, len(est.estimate)))
    kept = {name: np.empty((n, len(est.signal(name)))) for name in signals}
    outcome = np.zeros(n, np.int8)
    x[0] = est.estimate
    for name in signals:
        kept[name][0] = est.signal(name)
    last = 0  # the last sample accepted: dt is the time since it
    for k in range(1, n):
        x[k], outcome[k] = rule_step(est, gyr[k], acc[k], mag[k], t[k] - t[last])
        if outcome[k] < 2:
            last = k
        for name in signals:
            kept[name][k] = est.signal(name)
        if progress is not None and k % 5000 == 0:
            progress(k)
    return x, kept, outcome



#: The length of the update that re-reads a restarted pass's first sample, in its
#: sample intervals: a measurement without a time step.
REREAD_DT = 1e-6


def forward_pass(est, t, gyr, acc, mag, restart=True):
    """The forward pass the smoother starts from (DESIGN §14): :func:`run_rule` from the
    started estimator ``est`` (either engine) with every signal kept; with ``restart``,
    for a model whose ``smoothing`` names ``restart`` signals, a second pass from the
    same start with those signals at the first pass's last values (what the log taught
    the filter), which first re-reads sample 0 (an update of :data:`REREAD_DT` of a
    sample interval: the built-in re-aligns its heading there), so that its start, the
    smoother's arrival cost, is made with them. Returns ``(x, signals, outcome)`` of the
    pass the smoother holds."""
    names = [g.name for g in est.model.signals]
    start = est.snapshot()
    x, signals, outcome = run_rule(est, t, gyr, acc, mag, signals=names)
    if restart and est.model.smoothing_restart and len(x) > 1:
        learned = {name: signals[name][-1] for name in est.model.smoothing_restart}
        est.restart(start, learned)
        try:
            est.update(gyr[0], acc[0], reading(mag[0]), REREAD_DT * (t[1] - t[0]))
        except ValueError:  # a start sample the update refuses: the restart as it is
            est.restart(start, learned)
        x, signals, outcome = run_rule(est, t, gyr, acc, mag, signals=names)
    return x, signals, outcome


def smooth_started(est, t, gyr, acc, mag, series=(), progress=None, tol=1e-9, max_iter=20, window=None):
    """Samples 0… of a stream smoothed from a started estimator ``est`` (of any
    engine): :func:`forward_pass` (one pass with ``window``), then
    ``engines.smoother.smooth_pass`` with ``est``'s parameters (``window``: the moving
    horizon of that many samples, ``Smoother.solve_windows``: a window sees no further
    than its lag). Returns ``(x, {name: (N, size)}, outcome, x_filter)``: the smoothed
    estimates (N, nx), every signal of the forward pass and the outputs of the smoothed
    estimates named in ``series``, the forward pass's outcome and estimates."""
    model = est.model
    x, signals, outcome = forward_pass(est, t, gyr, acc, mag, restart=window is None or window >= len(t))
    xs = smooth_pass(model, est.params, t, gyr, acc, mag, x, signals, est.h, outcome, tol, max_iter, progress, window)
    outputs = [n for n in series if n in {out.name for out in model.outputs}]
    return xs, {**signals, **(est.output_rows(xs, outputs) if outputs else {})}, outcome, x


class ModelEstimator:
    """A model's estimator. ``solver``: ``"ipopt"`` (reference) or ``"embedded"`` (the
    solver of its C); ``params``: ``{name: value}`` over the model's defaults.
    ``check_embedded``: with ``solver="ipopt"``, also run the embedded solver on every
    sample's problem (the same prediction, weights and signals) and keep the largest
    difference of the two solutions in ``max_embedded_diff``."""

    def __init__(self, model, solver="embedded", params=None, check_embedded=False):
        if solver not in SOLVERS:
            raise ValueError(f"solver must be one of {SOLVERS}, got {solver!r}")
        self.model, self.built = model, model.build()
        self.solver, self.check_embedded = solver, check_embedded and solver == "ipopt"
        self.params = model.param_vector(params)
        self._ipopt, self._ipopt_names = ipopt_solver(self.built) if solver == "ipopt" else (None, ())
        self.slices = model.slices()
        self._q = self.slices[model.quaternion_block.name]
        self._index = {par.name: i for i, par in enumerate(model.parameters)}
        self.signal_slices = model.slices("signals")
        self.x = self.h = self.s = None
        self.samples = self.iterations = self.ipopt_failures = 0
        self.max_embedded_diff = 0.0

    def snapshot(self):
        """The state, for :meth:`restart`."""
        return self.x.copy(), self.h.copy(), self.s.copy()

    def restart(self, snapshot, signals):
        """Start again from a :meth:`snapshot`, the ``signals`` (``{name: value}``) set."""
        self.x, self.h, self.s = (v.copy() for v in snapshot)
        for name, value in signals.items():
            self.s[self.signal_slices[name]] = value
        self.samples = self.iterations = 0
        self.prediction = self.x.copy()
        return self

    def init(self, acc=None, mag=None, x=None, h=None, q=None):
        """Start from one accelerometer and magnetometer sample (the ``init`` Function:
        TRIAD, the field's dip; ``mag=None``: no magnetometer, the tilt from ``acc`` at
        heading zero, the field along N's x axis), from a given state ``x`` and field ``h`` (the signals
        from the sample they imply, ``init_state``), or from an attitude ``q`` and field
        ``h`` (every other block at its init, ``init_attitude``)."""
        if q is not None and h is not None:
            q = check_vector(q, "q", size=4, nonzero=True)
            h = check_vector(h, "h", nonzero=True)
            h = h / np.linalg.norm(h)
            out = self.built.numeric("init_attitude")(q=q / np.linalg.norm(q), h=h, p=self.params)
            self.x, self.h, self.s = np.array(out["x"]).ravel(), h, np.array(out["s"]).ravel()
        elif x is not None and h is not None:
            x = check_vector(x, "x", size=self.built.nx).copy()
            h = check_vector(h, "h", nonzero=True)
            if not np.any(x[self._q] != 0):
                raise ValueError(f"x: the quaternion block {self.model.quaternion_block.name!r} is zero")
            x[self._q] /= np.linalg.norm(x[self._q])
            self.x, self.h = x, h / np.linalg.norm(h)
            self.s = np.array(self.built.numeric("init_state")(x=self.x, h=self.h, p=self.params)["s"]).ravel()
        elif acc is not None:
            acc = check_vector(acc, "acc", nonzero=True)
            mag_ok = mag is not None
            mag = check_vector(mag, "mag", nonzero=True) if mag_ok else np.zeros(3)
            out = self.built.numeric("init")(acc=acc, mag=mag, mag_ok=float(mag_ok), p=self.params)
            self.x, self.h, self.s = (np.array(out[k]).ravel() for k in ("x", "h", "s"))
        else:
            raise ValueError("init needs an acc sample (and mag, unless there is none), x and h, or q and h")
        self.samples = self.iterations = self.ipopt_failures = 0
        self.max_embedded_diff = 0.0
        self.prediction = self.x.copy()
        return self

    def update(self, gyr, acc, mag, dt):
        """One sample; returns the estimate ``x`` (every block, stacked). ``mag=None``: a
        sample without a magnetometer reading (``mag_ok`` 0). A bad input or result
        raises ``ValueError`` naming the sample; the state is then unchanged."""
        if self.x is None:
            raise RuntimeError("call init() before update()")
        k = self.samples
        gyr, acc, mag, dt = check_sample(gyr, acc, mag, dt, k)
        mag_ok = float(mag is not None)
        # Every Function is called by its inputs' names (derive.SAMPLE and the state).
        sample = dict(gyr=gyr, acc=acc, mag=np.zeros(3) if mag is None else mag, mag_ok=mag_ok, dt=dt, h=self.h,
                      p=self.params, x_prev=self.x, s_prev=self.s)
        xhat = np.array(self.built.numeric("predict")(**sample)["xhat"]).ravel()
        measured = self.built.numeric("weights")(xhat=xhat, **sample)
        w, s = (np.array(measured[k]).ravel() for k in ("w", "s"))
        sample.update(xhat=xhat, s=s)
        if self.solver == "embedded":
            x, self.iterations = self._embedded(w, xhat, sample)
        else:
            values = dict(w=w, **sample)
            data = np.concatenate([np.atleast_1d(values[name]) for name in self._ipopt_names])
            sol = self._ipopt(x0=xhat, p=data, lbg=0, ubg=0)
            self.ipopt_failures += not self._ipopt.stats()["success"]
            x = np.array(sol["x"]).ravel()
            x[self._q] /= np.linalg.norm(x[self._q])
            self.iterations = 0
            if self.check_embedded:
                diff = float(np.abs(self._embedded(w, xhat, sample)[0] - x).max())
                self.max_embedded_diff = max(self.max_embedded_diff, diff)
        s_next = np.array(self.built.numeric("correct")(x=x, **sample)["s_next"]).ravel()
        if not finite_with_unit(x, self._q) or not np.all(np.isfinite(s_next)):
            H = np.array(self.built.numeric("normal")(**{**sample, "x": xhat}, w=w)["H"])
            reason = why_singular(self.model, H, w)
            raise ValueError(f"sample {k}: " + (f"no Gauss-Newton step: {reason}" if reason else
                                                "non-finite or invalid result") + "; the state is unchanged")
        self.x, self.s, self.prediction, self.weights = x, s_next, xhat, w
        self.samples += 1
        return self.x.copy()

    def _embedded(self, w, xhat, sample):
        """The embedded solve of one sample's problem: ``(x, steps)`` (the loop and
        stopping rule of ``problem.iterate``)."""
        step = self.built.numeric("step")

        def one_step(x):
            out = step(x=x, w=w, **sample)
            return out["x_next"], out["step2"]

        return iterate(one_step, xhat, self.params[self._index["solve_tol"]],
                       self.params[self._index["solve_max_iter"]], self.built.min_iterations)

    def propagate(self, gyr, dt):
        """Bridge a sample whose accelerometer or magnetometer is unusable with the gyro
        alone (``Model.bridge``: the predictions, the signals' bridge rules); the same
        checks as :meth:`update`. Returns the estimate."""
        if self.x is None:
            raise RuntimeError("call init() before propagate()")
        k = self.samples
        if not self.built.bridges:
            raise ValueError(f"sample {k}: model {self.model.name!r} predicts from the accelerometer or "
                             "magnetometer, so cannot bridge a sample without them")
        gyr = check_vector(gyr, "gyr", k)
        dt = check_dt(dt, k, gyr)
        out = self.built.numeric("propagate")(x_prev=self.x, s_prev=self.s, gyr=gyr, dt=dt, h=self.h, p=self.params)
        x, s = np.array(out["x"]).ravel(), np.array(out["s"]).ravel()
        if not float(out["ok"]):
            raise ValueError(f"sample {k}: the gyro cannot bridge this sample (model {self.model.name!r}'s bridge "
                             "gate); the state is unchanged")
        if not finite_with_unit(x, self._q) or not np.all(np.isfinite(s)):
            raise ValueError(f"sample {k}: non-finite or invalid result; the state is unchanged")
        self.x, self.s, self.prediction, self.iterations = x, s, x, 0
        self.samples += 1
        return self.x.copy()

    def run(self, gyr, acc, mag, dt, progress=None):
        """N updates (``dt`` a scalar or N values): a :class:`Run`."""
        return run_updates(self, gyr, acc, mag, dt, progress)

    def smooth(self, t, gyr, acc, mag, progress=None):
        """The samples ``0 … N−1`` at times ``t`` smoothed (``engines.smoother``: the
        whole log as one problem) from this started estimator, whose state is sample 0's
        (``init`` on it): a :class:`Run` of the smoothed estimates, the signals of the
        forward pass and the outputs of the smoothed estimates. ``mag`` rows of three NaN:
        no magnetometer."""
        xs, signals, _, _ = smooth_started(self, t, gyr, acc, mag, progress=progress)
        blocks = {name: xs[:, sl] for name, sl in self.slices.items()}
        return Run(xs, blocks, signals, None, np.zeros(len(xs), dtype=int), self.output_rows(xs))

    def block(self, name):
        """The current estimate of block ``name``."""
        if name not in self.slices:
            raise ValueError(f"model {self.model.name!r} has no block {name!r}: {sorted(self.slices)}")
        return self.x[self.slices[name]].copy()

    def signal(self, name):
        """The current value of signal ``name``."""
        if name not in self.signal_slices:
            raise ValueError(f"model {self.model.name!r} has no signal {name!r}: {sorted(self.signal_slices)}")
        return self.s[self.signal_slices[name]].copy()

    def output(self, name):
        """The current value of output ``name`` (``Model.output``)."""
        return self.output_rows(self.x[None, :], (name,))[name][0]

    def output_rows(self, x, names=None):
        """``{name: (N, size)}``: the outputs ``names`` (default: all) at the estimates
        ``x`` (N rows), with this estimator's field and parameters."""
        known = {out.name for out in self.model.outputs}
        names = sorted(known) if names is None else names
        for name in names:
            if name not in known:
                raise ValueError(f"model {self.model.name!r} has no output {name!r}: {sorted(known)}")
        x = np.atleast_2d(np.asarray(x, dtype=float))
        return {name: np.array(self.built[f"output_{name}"].map(len(x))(x.T, self.h, self.params)).T.reshape(len(x), -1)
                for name in names}

    @property
    def quaternion(self):
        return self.x[self._q].copy()

    @property
    def estimate(self):
        return self.x.copy()

    @property
    def euler(self):
        return np.array(self.built["euler"](self.quaternion)).ravel()

