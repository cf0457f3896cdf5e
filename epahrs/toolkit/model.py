"""A user's estimator, declared once: state blocks, parameters, residual terms.

The per-sample problem every model poses (``docs/toolkit.md``)::

    x̃ = argmin_x  Σ_i w_i ρ_i(‖r_i(x, x̂, u, h, p)‖²)   s.t.  qᵀq = 1

over the state blocks ``x_j`` (one unit quaternion ``q``, on its manifold; Euclidean
blocks), each predicted from the previous estimate, ``x̂_j = f_j(x⁻, u, Δt, p)``; ``u``
the sample (gyro, accelerometer, magnetometer, ``Δt``), ``h`` the unit reference field
of N (read at init), ``p`` the declared parameters. A prior is a term like any other
(``x̂_j − x_j``). Everything else is derived from the declaration
(:mod:`epahrs.toolkit.solvers`): the IPOPT reference, the Gauss-Newton solver on the
manifold (AD Jacobians, IRLS for robust losses), the Python estimator, the C library.

``time_weight(Δt, τ)`` is the built-in estimator's per-sample weight of a time constant
(``time_weight``, ``docs/estimator.md``, "Rates")::

    m = Model("tilt")
    q = m.quaternion("q")
    tau = m.parameter("tau_acc")
    m.term("acc", rotate_to_body(q.x, -m.gravity) - m.acc, weight=time_weight(m.dt, tau) / m.g0**2)
    m.term("prior", q.hat - q.x)
"""

from __future__ import annotations

import dataclasses
import keyword
import re

import casadi as ca
import numpy as np

from ..parameters import BY_NAME, Parameter
from ..symbolic.quaternion import exp, product
from ..symbolic.scalar import exp_neg
from .derive import ModelError, build, check_determined
from .losses import Loss, Quadratic

#: Every model has these parameters of ``parameters.PARAMETERS``: its frame, gravity
#: and how precisely to solve.
BASE_PARAMETERS = ("frame", "g0", "solve_tol", "solve_max_iter")
_IDENTIFIER = re.compile(r"^[a-z][a-z0-9_]*$")


def propagate(q, omega, dt):
    """``q ⊗ exp(½ ω Δt)``: the attitude turned by the body rate ``ω`` over ``Δt``
    (eq. 9), without libm (``quaternion.exp``)."""
    return product(q, exp(omega, 0.5 * dt))


def at_sample(v, omega, lag):
    """A reading of the instant ``lag`` seconds before its sample (an accelerometer's or
    a magnetometer's averaged over the sample interval ``Δt``: ``lag = Δt/2``) in the
    body frame at the sample, where the gyro's step (:func:`propagate`) leaves the
    attitude: ``v`` turned by ``−ω lag``, to first order, ``v − (ω lag)×v``
    (``docs/estimator.md``, "Readings of the interval")."""
    return v - ca.cross(lag * omega, v)


def decay(dt, tau):
    """``e^(−Δt/τ)``, a first-order decay over one sample (1 for ``τ = inf``), as the
    built-in estimator computes it (``scalar.exp_neg``)."""
    return exp_neg(dt / tau)


class Block:
    """A state block: ``x`` its value in the solve, ``hat`` its prediction, ``prev``
    the previous estimate (for predictions only)."""

    def __init__(self, name, kind, size, unit, doc):
        self.name, self.kind, self.size, self.unit, self.doc = name, kind, size, unit, doc
        self.x = ca.SX.sym(name, size)
        self.hat = ca.SX.sym(name + "_hat", size)
        self.prev = ca.SX.sym(name + "_prev", size)
        self.prediction = None
        self.init = None
        self.columns = ("qw", "qx", "qy", "qz") if kind == "quaternion" else tuple(f"{name}_{i}" for i in range(size))

    @property
    def dof(self):
        """Size of its tangent space: 3 for the quaternion."""
        return 3 if self.kind == "quaternion" else self.size

    def __repr__(self):
        return f"Block({self.name!r}, {self.kind}, {self.size})"


class Signal:
    """A state that is not solved for but follows its declared rule (DESIGN §12):
    ``prev`` its value before this sample, ``now`` its value after this sample's rule
    ``s_k = g(s_{k−1}, u_k, x̂_k or x̃_k, p)`` (:meth:`Model.update`). A rule that reads
    a block's ``x`` runs after the solve (an observer); any other runs before it, and
    the terms, weights and gates may read its ``now``."""

    def __init__(self, name, size, unit, doc, init, start):
        self.name, self.size, self.unit, self.doc = name, size, unit, doc
        self.prev = ca.SX.sym(name + "_prev", size)
        self.now = ca.SX.sym(name + "_now", size)
        self.init, self.start = init, start
        self.rule = self.prev
        self.columns = None

    def __repr__(self):
        return f"Signal({self.name!r}, {self.size})"


class Output:
    """A quantity derived from the estimate and not kept in the state (:meth:`Model.output`):
    ``expression`` reads the blocks' ``x``, the field and the parameters."""

    def __init__(self, name, size, unit, doc, expression, columns):
        self.name, self.size, self.unit, self.doc = name, size, unit, doc
        self.expression, self.columns = expression, columns

    def __repr__(self):
        return f"Output({self.name!r}, {self.size})"


class Term:
    """A residual term ``w · ρ(‖r‖²)``, switched off (weight 0) where ``gate`` is false."""

    def __init__(self, name, residual, weight, loss, gate):
        self.name, self.residual, self.weight, self.loss, self.gate = name, residual, weight, loss, gate

    @property
    def gated_weight(self):
        w = ca.SX(self.weight)
        return w if self.gate is None else ca.if_else(self.gate, w, 0)

    def __repr__(self):
        return f"Term({self.name!r}, {self.residual.numel()}, {self.loss!r})"


class Model:
    """The declaration of an estimator. Symbols to write expressions with: the sample
    ``gyr``, ``acc``, ``mag`` (3 each, the sensor's units), ``mag_ok`` (1 where the
    sample has a magnetometer reading, 0 where not, ``mag`` then zero: a term that reads
    ``mag`` should be gated by it) and ``dt`` (s); the unit
    reference field ``field`` in N; the frame's ``gravity`` (m/s²), ``up``, ``north``
    and ``east``; ``g0``; each block's ``x``, ``hat`` and ``prev``; each parameter's
    symbol (:meth:`parameter`)."""

    def __init__(self, name, doc=""):
        if not isinstance(name, str) or not _IDENTIFIER.match(name):
            raise ModelError(f"model name {name!r}: use lower-case letters, digits and _ (a C identifier)")
        self.name, self.doc = name, doc
        self.gyr, self.acc, self.mag = (ca.SX.sym(n, 3) for n in ("gyr", "acc", "mag"))
        self.mag_ok = ca.SX.sym("mag_ok")  # 1: the sample has a magnetometer reading; 0: none (mag is 0)
        self.dt = ca.SX.sym("dt")
        self.field = ca.SX.sym("h", 3)
        self.blocks, self.terms, self.parameters, self.signals, self.outputs = [], [], [], [], []
        self.min_steps = None  #: least Gauss-Newton steps per sample (:meth:`solver`); None: by the losses
        self.closed_form = None  #: ``(step, blocks, terms)`` of :meth:`register_step`; None: the generic one
        self.bridges = {}  #: ``{block or signal name: rule}`` of :meth:`bridge`
        self.smoothing_params = {}  #: of :meth:`smoothing`
        self.smoothing_final = ()  #: of :meth:`smoothing`
        self.smoothing_restart = ()  #: of :meth:`smoothing`
        self._smoothing_model = None  #: of :meth:`smoothing`: a function that makes it
        self._presets = {}  #: ``{name: {parameter: value}}`` as given to :meth:`preset`
        self.bridge_gate = None  #: where ``propagate`` may bridge (:meth:`bridge`); None: always
        self._symbols = {}
        self.derived = {}  #: what is derived from the declaration (Functions, C), cleared when it changes
        for pname in BASE_PARAMETERS:
            self.parameter(pname)
        frame, self.g0 = self.symbol("frame"), self.symbol("g0")
        self.gravity = ca.vertcat(0, 0, self.g0 * (1 - 2 * frame))  # NED: +g0 z, ENU: −g0 z
        self.north = ca.vertcat(1 - frame, frame, 0)
        self.up = ca.vertcat(0, 0, 2 * frame - 1)
        self.east = ca.cross(self.north, self.up)

    # --------------------------------------------------------------- declaring
    def parameter(self, name, default=None, unit="", lo=None, hi=None, doc="", lo_open=False, hi_open=False):
        """The symbol of parameter ``name``: one of ``parameters.PARAMETERS`` (give the
        name alone), or a new one with its default, unit, range ``[lo, hi]`` (open ends
        with ``lo_open``/``hi_open``; ``math.inf`` allowed) and one line of doc. It
        becomes a field of the model's config (Python and C)."""
        if not isinstance(name, str) or not _IDENTIFIER.match(name) or keyword.iskeyword(name):
            raise ModelError(f"parameter name {name!r}: use lower-case letters, digits and _")
        if name in self._symbols:
            raise ModelError(f"parameter {name!r} declared twice")
        if default is None:
            if name not in BY_NAME or not BY_NAME[name].runtime:
                raise ModelError(f"parameter {name!r} is not in epahrs.parameters.PARAMETERS: give its default, "
                                 "unit, range (lo, hi) and doc")
            par = BY_NAME[name]
        else:
            if lo is None or hi is None:
                raise ModelError(f"parameter {name!r} has no range: give lo and hi (math.inf for none)")
            if isinstance(default, bool) or not isinstance(default, (int, float)):
                raise ModelError(f"parameter {name!r}: the default must be a number, got {default!r}")
            par = Parameter(name, float(default), unit, float(lo), float(hi), bool(lo_open), bool(hi_open), doc)
            if not par.contains(float(default)):
                raise ModelError(f"parameter {name!r}: default {default!r} outside its range {par.range_text()}")
        sym = ca.SX.sym(name)
        self.parameters.append(par)
        self._symbols[name] = sym
        return sym

    def solver(self, tol=None, min_steps=None, max_steps=None):
        """The model's own solver settings: the defaults of its ``solve_tol`` (the
        estimated error left at which the Gauss-Newton loop stops, rad) and
        ``solve_max_iter`` (most steps per sample) parameters, and the least steps per
        sample before the stopping rule may stop, ``min_steps`` (default 2: the rate of
        convergence measured from two steps, ``problem.iterate``, which is sound for a
        robust loss and a strongly nonlinear residual alike). ``min_steps=1`` lets one
        step stop, rated as quadratic convergence: for a model whose step is exact near
        the prediction, as the built-in's is, shown against IPOPT."""
        for name, value in (("solve_tol", tol), ("solve_max_iter", max_steps)):
            if value is None:
                continue
            i = next(i for i, par in enumerate(self.parameters) if par.name == name)
            par = self.parameters[i]
            try:
                value = par.check(value)
            except ValueError as err:
                raise ModelError(f"model {self.name!r}: {err}") from None
            self.parameters[i] = dataclasses.replace(par, default=value)
        if min_steps is not None:
            max_default = next(p.default for p in self.parameters if p.name == "solve_max_iter")
            if isinstance(min_steps, bool) or not isinstance(min_steps, int) or not 1 <= min_steps <= max_default:
                raise ModelError(f"model {self.name!r}: min_steps must be an integer in [1, solve_max_iter = "
                                 f"{max_default}], got {min_steps!r}")
            self.min_steps = min_steps
        self.derived.clear()

    def preset(self, name, values):
        """A named parameter set: ``values`` (``{parameter: value}``) over the defaults.
        ``model.presets[name]`` holds every parameter's value (``params=`` of the
        estimators); the C has ``NAME_config_<name>``. The defaults are the preset
        ``default`` (``NAME_config_default``). Checked when the model is built."""
        if not isinstance(name, str) or not _IDENTIFIER.match(name) or name == "default":
            raise ModelError(f"preset name {name!r}: use lower-case letters, digits and _ (not 'default': the "
                             "defaults are that preset)")
        unknown = sorted(set(values) - {par.name for par in self.parameters})
        if unknown:
            raise ModelError(f"preset {name!r}: model {self.name!r} has no parameter {unknown[0]!r}")
        self._presets[name] = dict(values)
        self.derived.clear()

    @property
    def presets(self):
        """``{name: {parameter: value}}`` of every preset (:meth:`preset`), each with
        every parameter: the preset's values over the defaults, so a parameter declared
        after the preset takes its default there."""
        return {name: {par.name: values.get(par.name, par.default) for par in self.parameters}
                for name, values in self._presets.items()}

    def bridge(self, item=None, rule=None, gate=None):
        """What ``propagate`` does, which bridges a sample whose accelerometer or
        magnetometer is unusable with the gyro alone: every block takes its prediction,
        or for a block ``item`` its ``rule`` (an expression of the blocks' ``prev``, the
        signals' ``prev``, the gyro, ``dt``, the field and the parameters: a block
        predicted from the accelerometer or magnetometer needs one); a signal ``item`` its
        ``rule`` (the same symbols and the blocks' bridged ``x``; a signal without one
        keeps its value). ``gate``: an expression of the gyro and the parameters, false
        where the gyro cannot bridge (``propagate`` then refuses the sample)."""
        if item is not None:
            if item not in self.signals and item not in self.blocks:
                raise ModelError(f"bridge: {item!r} is not a block or signal of model {self.name!r}")
            self.bridges[item.name] = ca.SX(rule)
        if gate is not None:
            self.bridge_gate = ca.SX(gate)
        self.derived.clear()

    def smoothing(self, values, final=(), restart=(), model=None):
        """Parameters the smoother (``engines.smoother``) takes over the filter's, as
        ``{name: value}``: for a signal that carries the filter's own estimate (the
        built-in's accelerometer low-passed in N with the filter's attitude), held by the
        smoother it would hold the filter's error. ``final``: signals the smoother holds
        at the forward pass's last value over the whole log, an estimate the whole log
        makes better than its start (the built-in's magnetometer offset and the
        references that follow it). ``restart``: signals whose last values start a
        second forward pass, what the log has taught the filter (the built-in's sphere
        fit of the offset: that pass moves the offset and re-aligns the heading as it
        re-reads the first sample, where the first started from the uncalibrated
        reading); the smoother starts from that pass
        (``engines.estimator.forward_pass``). ``model``: a function of no arguments
        that makes the model the smoother solves last, this one with blocks after its
        own (their predictions, terms and parameters), the same signals: states a
        filter would not pay for, only the whole log determines (the built-in's
        velocity, whose bound makes the accelerometer's mean in N gravity;
        :meth:`smoothing_model`)."""
        unknown = sorted(set(values) - {par.name for par in self.parameters})
        if unknown:
            raise ModelError(f"smoothing: model {self.name!r} has no parameter {unknown[0]!r}")
        names = {sig.name for sig in self.signals}
        missing = [name for name in (*final, *restart) if name not in names]
        if missing:
            raise ModelError(f"smoothing: model {self.name!r} has no signal {missing[0]!r}")
        if model is not None and not callable(model):
            raise ModelError(f"smoothing: model must be a function that makes the smoother's model, got {model!r}")
        self.smoothing_params, self.smoothing_final = dict(values), tuple(final)
        self.smoothing_restart, self._smoothing_model = tuple(restart), model
        self.derived.pop("smoothing_model", None)

    def smoothing_model(self):
        """The model of :meth:`smoothing`'s ``model`` (made once), checked to extend
        this one: its first blocks, its first parameters and its signals this model's,
        by name, kind and size; ``None`` if none was given."""
        if self._smoothing_model is None:
            return None
        if "smoothing_model" not in self.derived:
            rich = self._smoothing_model()
            if not isinstance(rich, Model):
                raise ModelError(f"smoothing: the model function of {self.name!r} gave {rich!r}, not a Model")

            def same(what, mine, its):
                ours = [(i.name, getattr(i, "kind", None), getattr(i, "size", None)) for i in mine]
                theirs = [(i.name, getattr(i, "kind", None), getattr(i, "size", None)) for i in its]
                if theirs[:len(ours)] != ours or (what == "signals" and len(theirs) != len(ours)):
                    raise ModelError(f"smoothing: model {rich.name!r} does not extend {self.name!r}: its {what} "
                                     f"{[t[0] for t in theirs]} do not begin with {[o[0] for o in ours]}")

            same("blocks", self.blocks, rich.blocks)
            same("parameters", self.parameters, rich.parameters)
            same("signals", self.signals, rich.signals)
            self.derived["smoothing_model"] = rich
        return self.derived["smoothing_model"]

    def register_step(self, step):
        """A hand-derived Gauss-Newton step for this model, used in place of the
        generic one (``solvers.gauss_newton_step``) by the Python estimator and the
        generator: ``step(w)`` returns ``(x_next, step2)``, the next iterate of every
        block stacked and ``|δ_q|²``, as expressions of the blocks' ``x`` and ``hat``,
        the signals, the sample, the parameters and ``w``, the terms' weights in the
        order they were added. ``Built["generic_step"]`` keeps the generic step, to
        hold the two equal (a test does, for the built-in model). A block or a term
        added after it leaves the registered step unused: it was derived for the terms
        it was registered with."""
        if not callable(step):
            raise ModelError(f"register_step: give a function of the terms' weights w, got {step!r}")
        self.closed_form = (step, len(self.blocks), len(self.terms))
        self.derived.clear()

    def symbol(self, name):
        """The symbol of a declared parameter."""
        if name not in self._symbols:
            raise ModelError(f"no parameter {name!r} in model {self.name!r}")
        return self._symbols[name]

    def quaternion(self, name="q", doc="attitude, body to N"):
        """The attitude block (exactly one per model): unit quaternion, scalar first.
        Predicted by the gyro, ``q⁻ ⊗ exp(½ ω Δt)``, unless :meth:`predict` says
        otherwise; started by TRIAD from the first sample."""
        if any(b.kind == "quaternion" for b in self.blocks):
            raise ModelError(f"block {name!r}: a model has exactly one quaternion block")
        block = self._block(name, "quaternion", 4, "", doc)
        block.prediction = propagate(block.prev, self.gyr, self.dt)
        return block

    def vector(self, name, size=3, unit="", doc="", init=None, columns=None):
        """A Euclidean block of ``size`` entries; predicted as the previous estimate
        (a random walk) unless :meth:`predict` says otherwise; started at ``init``
        (an expression of the first ``acc``, ``mag`` and the parameters; default 0).
        ``columns``: its ``size`` column names in ``epahrs run``'s CSV (default
        ``NAME_0``, ``NAME_1``, …)."""
        if not isinstance(size, int) or isinstance(size, bool) or size < 1:
            raise ModelError(f"block {name!r}: size must be a positive integer, got {size!r}")
        block = self._block(name, "vector", size, unit, doc)
        block.prediction = block.prev
        block.init = ca.SX.zeros(size) if init is None else init
        if columns is not None:
            block.columns = self._columns(f"block {name!r}", columns, size)
        return block

    def _columns(self, what, columns, size):
        """``columns`` checked: ``size`` new identifiers."""
        columns = tuple(columns)
        taken = {c for b in self.blocks + self.signals + self.outputs for c in (b.columns or ())}
        if len(columns) != size or not all(isinstance(c, str) and _IDENTIFIER.match(c) for c in columns):
            raise ModelError(f"{what}: columns must be {size} names of lower-case letters, digits and _, "
                             f"got {columns!r}")
        if len(set(columns)) != size or set(columns) & (taken | {"t"}):
            raise ModelError(f"{what}: columns {columns!r} repeat a name or take one of another block or signal")
        return columns

    def signal(self, name, size=1, init=None, unit="", doc="", start=None, columns=None):
        """A signal (:class:`Signal`): a state with a rule, not solved for (a filter,
        a timer, an observer, a history). It starts at ``init``, an expression of the
        first ``acc`` and ``mag``, the field, the parameters and the blocks' first
        ``x`` (default 0); started from a given state (``init_state``), at ``start``, an
        expression of the same symbols (default: ``init`` with the sample the state
        implies, gravity and the field in the body frame). It keeps its value until
        :meth:`update` gives its rule. ``columns``: its ``size`` column names in
        ``epahrs run``'s CSV, where only signals with columns are written."""
        self._check_name(name, "signal")
        if not isinstance(size, int) or isinstance(size, bool) or size < 1:
            raise ModelError(f"signal {name!r}: size must be a positive integer, got {size!r}")
        init = ca.SX.zeros(size) if init is None else ca.SX(init)
        sig = Signal(name, size, unit, doc, init, None if start is None else ca.SX(start))
        if columns is not None:
            sig.columns = self._columns(f"signal {name!r}", columns, size)
        self.signals.append(sig)
        self.derived.clear()
        return sig

    def output(self, name, expression, unit="", doc="", columns=None):
        """An output (:class:`Output`): a quantity derived from the estimate, an
        expression of the blocks' ``x``, the field and the parameters, computed when it
        is asked for and not kept in the state: ``NAME_get_<name>(state, config, out)``
        in C, ``ModelEstimator.output(name)`` and ``Run[name]`` in Python, and with
        ``columns`` (its column names) in ``epahrs run``'s CSV."""
        self._check_name(name, "output")
        expression = ca.SX(expression)
        if expression.size2() != 1 or expression.numel() < 1:
            raise ModelError(f"output {name!r}: the expression must be a column, got shape {expression.shape}")
        size = expression.numel()
        out = Output(name, size, unit, doc, expression,
                     None if columns is None else self._columns(f"output {name!r}", columns, size))
        self.outputs.append(out)
        self.derived.clear()
        return out

    def update(self, signal, rule):
        """The rule of ``signal``: its value after this sample, an expression of the
        signals' ``prev`` (and the ``now`` of those declared before it), the blocks'
        ``prev``, ``hat`` and ``x``, the sample, the field and the parameters."""
        if signal not in self.signals:
            raise ModelError(f"update: {signal!r} is not a signal of model {self.name!r}")
        signal.rule = ca.SX(rule)
        self.derived.clear()

    def _check_name(self, name, what):
        if not isinstance(name, str) or not _IDENTIFIER.match(name) or keyword.iskeyword(name):
            raise ModelError(f"{what} name {name!r}: use lower-case letters, digits and _")
        if name in {b.name for b in self.blocks + self.signals + self.outputs}:
            raise ModelError(f"{what} {name!r}: the name is taken by a block, a signal or an output")
        if name in ("euler", "iterations", "resets", "state", "quaternion"):
            raise ModelError(f"{what} name {name!r} is taken by the C API's getters")

    def _block(self, name, kind, size, unit, doc):
        self._check_name(name, "block")
        block = Block(name, kind, size, unit, doc)
        self.blocks.append(block)
        self.derived.clear()
        return block

    def predict(self, block, expression):
        """The prediction ``x̂`` of ``block``: an expression of the blocks' ``prev``, the
        sample, the field and the parameters."""
        block.prediction = expression
        self.derived.clear()

    def term(self, name, residual, weight=1.0, loss=None, gate=None):
        """Add the residual term ``weight · loss(‖residual‖²)``: ``residual`` a column of
        the blocks' ``x`` (and ``hat``, the sample, the field, the parameters);
        ``weight`` a scalar that does not depend on ``x`` (e.g. :func:`time_weight`);
        ``loss`` a :class:`~epahrs.toolkit.losses.Loss` (default quadratic); ``gate``
        a condition on the sample and the prediction, false to leave the term out."""
        if not isinstance(name, str) or not _IDENTIFIER.match(name):
            raise ModelError(f"term name {name!r}: use lower-case letters, digits and _")
        if name in {t.name for t in self.terms}:
            raise ModelError(f"term {name!r} added twice")
        loss = Quadratic() if loss is None else loss
        if not isinstance(loss, Loss):
            raise ModelError(f"term {name!r}: loss must be an epahrs.toolkit Loss (Huber, Cauchy, Loss(rho)), "
                             f"got {loss!r}")
        term = Term(name, ca.SX(residual), weight, loss, gate)
        self.terms.append(term)
        self.derived.clear()
        return term

    # --------------------------------------------------------------- derived
    @property
    def quaternion_block(self):
        return next(b for b in self.blocks if b.kind == "quaternion")

    @property
    def nx(self):
        return sum(b.size for b in self.blocks)

    @property
    def ns(self):
        return sum(s.size for s in self.signals)

    def slices(self, of="blocks"):
        """``{name: slice}`` of the stacked state ``x`` (``of="blocks"``) or of the
        stacked signals (``of="signals"``)."""
        out, start = {}, 0
        for b in getattr(self, of):
            out[b.name] = slice(start, start + b.size)
            start += b.size
        return out

    def stacked(self, what, of="blocks"):
        """``x``, ``hat`` or ``prev`` of every block (``prev`` or ``now`` of every
        signal, ``of="signals"``), stacked."""
        parts = [getattr(b, what) for b in getattr(self, of)]
        return ca.vertcat(*parts) if parts else ca.SX(0, 1)

    @property
    def p(self):
        return ca.vertcat(*[self._symbols[par.name] for par in self.parameters])

    def defaults(self):
        """The parameters' defaults as the runtime vector holds them."""
        return np.array([par.number(par.default) for par in self.parameters])

    def param_vector(self, values=None):
        """The runtime vector of the defaults with ``values`` (``{name: value}``)
        changed, each checked against its range, and refused (``ValueError`` naming the
        term or block) if with them the terms weigh a term by a non-finite number or
        leave a direction of the state free (``derive.check_determined``)."""
        values = dict(values or {})
        unknown = set(values) - {par.name for par in self.parameters}
        if unknown:
            raise ValueError(f"model {self.name!r} has no parameter {sorted(unknown)[0]!r}")
        p = np.array([par.number(par.check(values.get(par.name, par.default))) for par in self.parameters])
        changed = {k: v for k, v in values.items() if k not in ("frame", "solve_tol", "solve_max_iter")}
        if changed:
            check_determined(self, self.build(), p, ValueError,
                             " with " + ", ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}"
                                                  for k, v in changed.items()))
        return p

    def build(self):
        """Check the model and derive its Functions (:func:`~epahrs.toolkit.derive.build`,
        cached until the model changes): a :class:`ModelError` naming the culprit if
        it cannot be built."""
        if "built" not in self.derived:
            self.derived["built"] = build(self)
        return self.derived["built"]
