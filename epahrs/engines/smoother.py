"""The whole log as one problem (DESIGN §14, ``docs/smoothing.md``): any model smoothed.

Over the samples ``k = 0 … N−1`` the unknowns are the solved blocks ``x_k``. The cost is
every sample's terms, each with the prediction ``x̂_k = f(x_{k−1}, u_k)`` made from the
*smoothed* ``x_{k−1}``: the model's priors (``x̂ − x``, the quaternion's ``q̂ − q``)
become the process terms that link consecutive states, so a model smooths with no
declaration of its own::

    min  ½ Σ_b ‖x_0,b ⊟ x̄_0,b‖² + ½ Σ_{k≥1} Σ_i ω_i,k ρ_i(‖r_i(x_k, f(x_{k−1}, u_k), u_k)‖²)

``x̄_0`` the filter's start (the arrival cost). What the filter decides per sample is
taken from a forward pass and held: each term's weight at each sample (gates, the
start-up ramp, a missing magnetometer), the signals (rest detection, the bias, the
low-passes). The weights are the filter's, made to mean the same time constants: a
measurement of weight ``w`` against the prior of weight 1 is the steady state of a
random walk with gain ``k = c w/(1 + c w)`` (``c = 4`` for a term that reads the
attitude, whose prior weighs the rotation vector by ¼; 1 otherwise), and a smoother
with measurement weight ``w k`` against the same prior has that gain's time constant
(``k²/(1 − k) = Q/R``). Priors, the terms whose residual is ``c (x̂_b − x_b)`` of one
block, keep their weight.

Gauss-Newton on the manifold (IRLS for robust losses, ``ρ'`` at the current iterate),
started from the forward pass: each sample's terms read ``x_k`` and ``x_{k−1}`` only, so
the normal equations are block tridiagonal (block size the model's tangent size ``n``,
6 for the built-in, 9 with its velocity) and solved by their block Cholesky
factorisation in C (:func:`tridiagonal_solve`) in O(N n³). :func:`ipopt_reference`
poses the same problem to IPOPT. A model may name a richer model for the smoother
(``Model.smoothing``): :func:`extended` solves it last.
"""

from __future__ import annotations

import ctypes
import functools
import os

import casadi as ca
import numpy as np

from ..codegen.build import compile_library
from ..symbolic.problem import IPOPT_OPTIONS
from ..toolkit.derive import SAMPLE, _depends
from .rows import Rows
from ..toolkit.solvers import retract, tangent_size

#: Samples per evaluation of the per-sample terms (a bound on the memory of one pass),
#: for a tangent of 6 (the built-in's; a larger one takes fewer).
CHUNK = 200_000
#: Most halvings of a Gauss-Newton step that does not lower the cost.
HALVINGS = 12
#: The largest step at which a model's own smoother stops when its smoothing model's
#: (``Model.smoothing``) follows: a start for that one, which converges from it.
START_TOL = 1e-3
#: The block-tridiagonal solve (:func:`tridiagonal_solve`), in C.
TRIDIAGONAL_SOURCE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "tridiagonal.c")


def is_prior(model, term):
    """A term whose residual is ``C (x̂_b − x_b)`` of one block ``b``, ``C`` constant in
    the state: a prior, which the smoother keeps as the process term."""
    x, hat = model.stacked("x"), model.stacked("hat")
    r = term.residual
    if not _depends(r, [hat]):
        return False
    jx, jh = ca.jacobian(r, x), ca.jacobian(r, hat)
    return bool(ca.is_equal(ca.simplify(jx + jh), ca.SX.zeros(jx.shape))) and not _depends(jx, [x, hat]) and \
        not _depends(r, [model.stacked("prev"), model.stacked("prev", "signals"), model.stacked("now", "signals"),
                         model.gyr, model.acc, model.mag])


def time_constant_factor(model, term):
    """``w ↦ w k(w)``, the smoother's weight of a measurement term of filter weight ``w``
    (the module's docstring); the identity for a prior."""
    if is_prior(model, term):
        return lambda w: w
    c = 4.0 if _depends(term.residual, [model.quaternion_block.x]) else 1.0
    return lambda w: w * c * w / (1 + c * w)


def smooth_pass(model, params, t, gyr, acc, mag, x, signals, h, outcome=None, tol=1e-9, max_iter=20,
                progress=None, window=None):
    """The samples ``0 … N−1`` smoothed from a forward pass of the model's estimator
    with the runtime vector ``params``: its estimates ``x`` (N, nx), signals ``{name:
    (N, size)}`` (every signal), reference field ``h`` and ``outcome`` (the rule of
    ``epahrs run``, ``engines.runs.run_started``); :meth:`Smoother.solve` from ``x``
    (``progress(iteration, cost, largest step)``), or with ``window`` below ``N`` the
    moving horizon of :meth:`Smoother.solve_windows`. The whole log of a model with a
    smoothing model (``Model.smoothing``) is solved to :data:`START_TOL`, then again as
    that model's (:func:`extended`). Returns the smoothed ``x``."""
    names = [g.name for g in model.signals]
    stacked = np.column_stack([signals[n] for n in names]) if names else np.zeros((len(x), 0))
    smoother = Smoother(model, vector=params)
    prob = smoother.problem(t, gyr, acc, mag, x, stacked, h, outcome)
    if window is not None and window < len(x):
        return smoother.solve_windows(prob, x, window, tol, max_iter)
    richer = model.smoothing_model() is not None and len(x) > 1  # one sample: nothing determines an added block
    xs = smoother.solve(prob, x, max(tol, START_TOL) if richer else tol, max_iter, progress)[0]
    if not richer:
        return xs
    del prob, smoother  # their memory, before the larger problem's
    return extended(model, params, (t, gyr, acc, mag), x, stacked, h, outcome, xs, tol, max_iter, progress)


def extended(model, params, sensors, x, signals, h, outcome, xs, tol=1e-9, max_iter=20, progress=None):
    """The whole log as the problem of ``model``'s smoothing model (``Model.smoothing``:
    ``model`` with more blocks), from ``xs``, the solution of ``model``'s own
    (:func:`smooth_pass`): the terms' weights those of the forward pass ``x`` (its
    ``signals`` stacked, ``h``, ``outcome``); the added blocks started at zero (the
    problem is linear in the built-in's velocity: the first step finds it; a first step
    in the velocity alone, the rest held, took as many iterations); the arrival cost on
    ``model``'s blocks only (an added block's start is not the filter's). The added
    parameters take their defaults. Returns ``x`` (N, nx) of ``model``'s blocks."""
    smoother, prob = extended_problem(model, params, sensors, x, signals, h, outcome)
    added = np.zeros((len(xs), smoother.model.nx - model.nx))
    return smoother.solve(prob, np.hstack([xs, added]), tol, max_iter, progress)[0][:, :model.nx]


def extended_problem(model, params, sensors, x, signals, h, outcome):
    """The :class:`Smoother` of ``model``'s smoothing model and its problem, as
    :func:`extended` solves it: ``params`` with the added parameters' defaults, the
    arrival cost on ``model``'s blocks only, the weights those of the forward pass ``x``
    (the added blocks at zero there). Returns ``(smoother, problem)``."""
    rich = model.smoothing_model()
    vector = np.concatenate([np.asarray(params, dtype=float), rich.defaults()[len(model.parameters):]])
    smoother = Smoother(rich, vector=vector, arrival=[b.name for b in model.blocks])
    added = np.zeros((len(x), rich.nx - model.nx))
    return smoother, smoother.problem(*sensors, np.hstack([x, added]), signals, h, outcome)


class Smoother:
    """The smoother of ``model`` with the parameters ``params`` (``{name: value}`` over
    the defaults) or the runtime vector ``vector``, then the model's ``smoothing`` over
    them: :meth:`problem` from a forward pass, then :meth:`solve` (:func:`smooth_pass`
    runs both)."""

    def __init__(self, model, params=None, vector=None, arrival=None):
        self.model, self.built = model, model.build()
        #: The blocks the arrival cost holds at the filter's start (default every one).
        self.arrival = [b.name for b in model.blocks] if arrival is None else list(arrival)
        if vector is not None:  # a runtime vector (an estimator's), as given
            vector = np.array(vector, dtype=float)
            for i, par in enumerate(model.parameters):
                if par.name in model.smoothing_params:
                    vector[i] = par.number(model.smoothing_params[par.name])
            self.params = vector
        else:
            self.params = model.param_vector({**(params or {}), **model.smoothing_params})
        self.blocks = [(b.kind, b.size) for b in model.blocks]
        self.n = sum(tangent_size(kind, ca.SX.sym("x", size)) for kind, size in self.blocks)
        self._local, self._arrival = self._functions()
        self._rows = {name: Rows(fn) for name, fn in (("local", self._local), ("cost", self._cost),
                                                      ("predict", self.built["predict"]),
                                                      ("weights", self.built["weights"]))}

    def _functions(self):
        model = self.model
        x, hat, prev = model.stacked("x"), model.stacked("hat"), model.stacked("prev")
        s_prev, s_now = model.stacked("prev", "signals"), model.stacked("now", "signals")
        sample = [model.gyr, model.acc, model.mag, model.mag_ok, model.dt, model.field, model.p]
        w = ca.SX.sym("w", len(model.terms))
        pred = self.built["predict"](x_prev=prev, s_prev=s_prev, **dict(zip(SAMPLE, sample)))["xhat"]
        d_cur, d_prev = ca.SX.sym("dc", self.n), ca.SX.sym("dp", self.n)
        x_c, x_p = self._retracted(x, d_cur), self._retracted(prev, d_prev)
        scaled = [time_constant_factor(model, t)(w[i]) for i, t in enumerate(model.terms)]
        res, cost = [], 0
        for i, t in enumerate(model.terms):
            r = ca.substitute(t.residual, hat, pred)
            r = ca.substitute(ca.substitute(r, x, x_c), prev, x_p)
            r0 = ca.substitute(r, ca.vertcat(d_cur, d_prev), ca.DM.zeros(2 * self.n))
            omega = scaled[i] if t.loss.quadratic else scaled[i] * t.loss.weight(ca.sumsqr(r0))
            res.append(ca.sqrt(omega) * r)
            cost += scaled[i] * t.loss.rho(ca.sumsqr(r0))
        R = ca.vertcat(*res)
        both = ca.vertcat(d_cur, d_prev)
        J = ca.substitute(ca.jacobian(R, both), both, ca.DM.zeros(2 * self.n))
        R0 = ca.substitute(R, both, ca.DM.zeros(2 * self.n))
        Jc, Jp = J[:, :self.n], J[:, self.n:]
        self._cost = ca.Function("smooth_cost", [x, prev, s_prev, s_now, *sample, w],
                                 [ca.substitute(0.5 * cost, ca.vertcat(d_cur, d_prev), ca.DM.zeros(2 * self.n))],
                                 ["x", "x_prev", "s_prev", "s", *SAMPLE, "w"], ["f"])
        local = ca.Function("smooth_local", [x, prev, s_prev, s_now, *sample, w],
                            [0.5 * cost, Jc.T @ Jc, Jp.T @ Jp, Jp.T @ Jc, Jc.T @ R0, Jp.T @ R0],
                            ["x", "x_prev", "s_prev", "s", *SAMPLE, "w"], ["f", "Dc", "Dp", "O", "gc", "gp"],
                            {"cse": True})
        start = ca.SX.sym("x0", x.numel())
        r = ca.vertcat(*[start[sl] - x_c[sl] for name, sl in model.slices().items() if name in self.arrival])
        J0 = ca.substitute(ca.jacobian(r, d_cur), d_cur, ca.DM.zeros(self.n))
        r0 = ca.substitute(r, d_cur, ca.DM.zeros(self.n))
        arrival = ca.Function("smooth_arrival", [x, start], [0.5 * ca.sumsqr(r0), J0.T @ J0, J0.T @ r0],
                              ["x", "x0"], ["f", "D", "g"])
        return local, arrival

    def _retracted(self, x, d):
        out, at, td = [], 0, 0
        for kind, size in self.blocks:
            xb = x[at:at + size]
            ts = tangent_size(kind, xb)
            out.append(retract(kind, xb, d[td:td + ts]))
            at, td = at + size, td + ts
        return ca.vertcat(*out)

    def _retract_rows(self, x, d):
        """``x ⊞ δ`` for every row (numpy)."""
        out, at, td = np.empty_like(x), 0, 0
        for kind, size in self.blocks:
            if kind == "quaternion":
                q, v = x[:, at:at + 4], 0.5 * d[:, td:td + 3]
                w0, vq = q[:, :1], q[:, 1:]
                prod = np.column_stack([w0[:, 0] - np.sum(vq * v, axis=1),
                                        w0 * v + vq + np.cross(vq, v)])
                out[:, at:at + 4] = prod / np.linalg.norm(prod, axis=1, keepdims=True)
                td += 3
            else:
                out[:, at:at + size] = x[:, at:at + size] + d[:, td:td + size]
                td += size
            at += size
        return out

    def problem(self, t, gyr, acc, mag, x, signals, h, outcome=None):
        """The held data of a forward pass: the filter's estimates ``x`` (N, nx), its
        signals (N, ns; the model's ``final`` signals are written there, each its last
        row's, which leaves such an array as it is) and reference field ``h`` on the
        samples (a magnetometer row of three NaN: none), and ``outcome``
        (``engines.runs.run_started``'s); returns the problem :meth:`solve` takes."""
        mag = np.asarray(mag, dtype=float)
        mag_ok = (~np.all(np.isnan(mag), axis=1)).astype(float)
        mag = np.where(mag_ok[:, None] > 0, mag, 0.0)
        dt = np.diff(t)
        data = dict(gyr=np.asarray(gyr, dtype=float)[1:], acc=np.asarray(acc, dtype=float)[1:], mag=mag[1:],
                    mag_ok=mag_ok[1:], dt=dt)
        h = np.asarray(h, dtype=float)
        signals = np.asarray(signals, dtype=float)
        for name in self.model.smoothing_final:  # held at the forward pass's last value, in place
            sl = self.model.slices("signals")[name]
            signals[:, sl] = signals[-1, sl]
        common = dict(h=h, p=self.params, x_prev=x[:-1], s_prev=signals[:-1], **data)
        xhat = self._rows["predict"](**{k: common[k] for k in self.built["predict"].name_in()})["xhat"]
        out = self._rows["weights"](xhat=xhat, **{k: common[k] for k in self.built["weights"].name_in() if k != "xhat"})
        w_rows, s_rows = out["w"], out["s"]
        if outcome is not None:  # a bridged or skipped sample: its priors alone
            bad = np.asarray(outcome)[1:] != 0
            keep = np.array([is_prior(self.model, term) for term in self.model.terms])
            w_rows[bad] = np.where(keep, w_rows[bad], 0.0)
        return dict(data=data, w=w_rows, s_prev=signals[:-1], s=s_rows, x0=x[0].copy(), h=h)

    def solve(self, prob, x_init, tol=1e-10, max_iter=20, progress=None):
        """Gauss-Newton from ``x_init`` (N, nx) until the largest step component is below
        ``tol``, each step halved until the cost decreases (at most :data:`HALVINGS`
        times); returns ``(x (N, nx), iterations, cost)``."""
        x = np.array(x_init, dtype=float)
        cost = np.inf
        for it in range(1, max_iter + 1):
            D, O, g, cost = self._normal_equations(prob, x)
            d = tridiagonal_solve(D, O, -g)
            del D, O, g  # before the next iteration's
            full = float(np.abs(d).max())
            for _ in range(HALVINGS):
                x_new = self._retract_rows(x, d)
                new = self.cost(prob, x_new)
                if new <= cost * (1 + 1e-9) or full < tol:  # a rise beyond rounding: halve
                    break
                d *= 0.5
            x = x_new
            if progress is not None:
                progress(it, new, full)
            if full < tol:
                break
        return x, it, cost

    @staticmethod
    def window(prob, x, first, last):
        """The problem of the samples ``first … last`` (inclusive) of ``prob``, its
        arrival cost at the forward pass's estimate ``x[first]``."""
        return dict(data={k: v[first:last] for k, v in prob["data"].items()}, w=prob["w"][first:last],
                    s_prev=prob["s_prev"][first:last], s=prob["s"][first:last], x0=np.array(x[first]), h=prob["h"])

    def solve_windows(self, prob, x, window, tol=1e-10, max_iter=20):
        """The moving-horizon estimate (DESIGN §14): windows of ``window`` samples, each
        with the forward pass's estimate at its first sample as the arrival cost, ending
        every ``window // 4`` samples (and at the last); each sample's estimate is that of
        the first window that ends at or after it, so it uses at most ``window // 4 − 1``
        samples after it. ``window ≥ N``: the whole log, :meth:`solve`."""
        n = len(x)
        if window < 2:
            raise ValueError(f"window must be at least 2 samples, got {window}")
        if window >= n:
            return self.solve(prob, x, tol, max_iter)[0]
        stride = max(1, window // 4)
        ends = list(range(window - 1, n, stride))
        if ends[-1] != n - 1:
            ends.append(n - 1)
        out, done = np.array(x, dtype=float), -1
        for last in ends:
            first = last - window + 1
            xs = self.solve(self.window(prob, x, first, last), x[first:last + 1], tol, max_iter)[0]
            out[done + 1:last + 1] = xs[done + 1 - first:]
            done = last
        return out

    def cost(self, prob, x):
        """The smoother's cost at ``x`` (N, nx)."""
        N = len(x)
        f0 = float(self._arrival(x[0], prob["x0"])[0])
        data = prob["data"]
        for start in range(0, N - 1, CHUNK):
            sl = slice(start, min(N - 1, start + CHUNK))
            f0 += float(np.sum(self._rows["cost"](x=x[sl.start + 1:sl.stop + 1], x_prev=x[sl], s_prev=prob["s_prev"][sl],
                                                  s=prob["s"][sl], h=prob["h"], p=self.params, w=prob["w"][sl],
                                                  **{k: v[sl] for k, v in data.items()})["f"]))
        return f0

    def _normal_equations(self, prob, x):
        """The blocks of ``H`` (block tridiagonal: its diagonal blocks ``D`` (N, n²) and
        the blocks ``(k, k + 1)`` ``O`` (N − 1, n²), each flattened column by column), ``g``
        (N, n) and the cost, a chunk of samples at a time: sample ``k``'s terms give the
        blocks ``(k, k)`` (``Dc``), ``(k − 1, k − 1)`` (``Dp``) and ``(k − 1, k)`` (``O``)."""
        N, n = len(x), self.n
        D = np.zeros((N, n * n))
        O = np.empty((N - 1, n * n))
        g = np.zeros((N, n))
        f0, D0, g0 = self._arrival(x[0], prob["x0"])
        D[0] += np.array(D0).ravel(order="F")
        g[0] += np.array(g0).ravel()
        cost = float(f0)
        data = prob["data"]
        chunk = max(1, CHUNK * 36 // (n * n))  # the same memory for any block size
        for start in range(0, N - 1, chunk):
            sl = slice(start, min(N - 1, start + chunk))
            out = self._rows["local"](x=x[sl.start + 1:sl.stop + 1], x_prev=x[sl], s_prev=prob["s_prev"][sl],
                                      s=prob["s"][sl], h=prob["h"], p=self.params, w=prob["w"][sl],
                                      **{k: v[sl] for k, v in data.items()})
            cost += float(np.sum(out["f"]))
            D[sl.start + 1:sl.stop + 1] += out["Dc"]
            D[sl] += out["Dp"]
            O[sl] = out["O"]
            g[sl.start + 1:sl.stop + 1] += out["gc"]
            g[sl] += out["gp"]
        return D, O, g, cost


@functools.lru_cache(maxsize=None)
def _tridiagonal_library():
    lib = ctypes.CDLL(compile_library([TRIDIAGONAL_SOURCE], ["-O2", "-std=c99", "-Wall", "-Wextra", "-Werror"],
                               "epahrs_tridiagonal", None))
    lib.tridiagonal_solve.restype = ctypes.c_long
    lib.tridiagonal_solve.argtypes = [ctypes.c_long, ctypes.c_int] + [ctypes.c_void_p] * 3
    return lib


def tridiagonal_solve(D, O, b):
    """``H d = b`` for a symmetric positive definite block-tridiagonal ``H`` of diagonal
    blocks ``D`` (N, n²) and blocks ``(k, k + 1)`` ``O`` (N − 1, n²), each flattened
    column by column: its block Cholesky factorisation in C (``tridiagonal.c``),
    O(N n³), in place of ``D`` and ``O``. ``b``: (N, n); returns ``d`` (N, n). A block
    that is not positive definite: ``numpy.linalg.LinAlgError`` naming it."""
    N, n = b.shape
    D, O = np.ascontiguousarray(D, dtype=float), np.ascontiguousarray(O, dtype=float)
    d = np.array(b, dtype=float, order="C")
    if D.shape != (N, n * n) or O.shape != (max(N - 1, 0), n * n):
        raise ValueError(f"tridiagonal_solve: blocks of shapes {D.shape}, {O.shape} for a right-hand side {b.shape}")
    status = _tridiagonal_library().tridiagonal_solve(N, n, D.ctypes.data, O.ctypes.data, d.ctypes.data)
    if status:
        raise np.linalg.LinAlgError(f"the smoother's normal equations are not positive definite at sample "
                                    f"{status - 1}")
    return d


def ipopt_reference(smoother, prob, x_init):
    """The same problem as :meth:`Smoother.solve` for IPOPT (``casadi.nlpsol``, every
    ``x_k`` a variable, ``|q_k|² = 1`` constraints), started at ``x_init``: the
    reference for short logs. Returns ``x`` (N, nx)."""
    model = smoother.model
    N, nx = len(x_init), model.nx
    X = ca.MX.sym("X", nx, N)
    data, m = prob["data"], N - 1
    cost = smoother._cost.map(m)(x=X[:, 1:], x_prev=X[:, :-1], s_prev=prob["s_prev"].T, s=prob["s"].T,
                                 h=np.tile(prob["h"][:, None], (1, m)), p=np.tile(smoother.params[:, None], (1, m)),
                                 w=prob["w"].T, **{k: np.atleast_2d(v.T) for k, v in data.items()})["f"]
    q = model.slices()[model.quaternion_block.name]
    start = prob["x0"]
    held = [sl for name, sl in model.slices().items() if name in smoother.arrival]
    f = ca.sum2(cost) + 0.5 * sum(ca.sumsqr(X[sl, 0] - start[sl]) for sl in held)
    g = ca.sum1(X[q, :] ** 2).T - 1
    solver = ca.nlpsol("smooth_ipopt", "ipopt", {"x": ca.vec(X), "f": f, "g": g},
                       {**IPOPT_OPTIONS, "ipopt.tol": 1e-12, "ipopt.acceptable_tol": 1e-12})
    sol = solver(x0=np.asarray(x_init).ravel(), lbg=0, ubg=0)
    if not solver.stats()["success"]:
        raise RuntimeError(f"IPOPT: {solver.stats()['return_status']}")
    return np.array(sol["x"]).reshape(N, nx)
