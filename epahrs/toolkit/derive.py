"""What a model's declaration gives: its checks and its CasADi Functions.

:func:`build` refuses a model that cannot work (:class:`ModelError`, naming the culprit)
and derives the Functions every engine runs, each with named inputs and outputs (the
Python estimator calls them by name, the C library's kernel calls are written from them).
One update is the sequence of DESIGN §12: predict, measure (the signals that run before
the solve, the weights), solve, correct (the signals that read the solution):

- ``init(acc, mag, p) → (x, h, s)``: TRIAD attitude and the field's dip from one sample,
  the other blocks and the signals at their ``init``;
- ``init_state(x, h, p) → s``: the signals' ``start`` for a given state (default: their
  ``init`` with the sample the attitude implies: gravity and the field in the body frame);
- ``init_attitude(q, h, p) → (x, s)``: a given unit attitude, the other blocks at
  their ``init`` and the signals at their ``start``, from the sample it implies;
- ``predict(x_prev, s_prev, gyr, acc, mag, dt, h, p) → xhat``: every block's prediction;
- ``weights(xhat, x_prev, s_prev, …) → (w, s)``: each term's weight at this sample, 0
  where its gate is false, and the signals after the rules that run before the solve
  (``s``; the others still at ``s_prev``), computed once per sample;
- ``step(x, xhat, x_prev, s_prev, s, …, w) → (x_next, step2)``: one Gauss-Newton step
  on the manifold: the model's registered one (``Model.register_step``), else
  ``generic_step`` (``solvers.gauss_newton_step``);
- ``objective(x, xhat, x_prev, s_prev, s, …, w) → f``: ``½ Σ w_i ρ_i(‖r_i‖²) / Σ w_i``,
  what the IPOPT reference minimises under ``qᵀq = 1``;
- ``correct(x, xhat, x_prev, s_prev, s, …) → s_next``: the signals after the rules
  that read the solution ``x``;
- ``propagate(x_prev, s_prev, gyr, dt, h, p) → (x, s, ok)``: a sample bridged by the
  gyro alone (``Model.bridge``): the predictions, the signals' bridge rules, and where
  that is allowed; only for a model whose predictions do not read the accelerometer or
  the magnetometer (``Built.bridges``);
- ``output_NAME(x, h, p) → out``: each output (``Model.output``);
- ``euler(q) → rpy``.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..symbolic.initial import field_from_sample, level_axis, triad
from ..symbolic.numeric import Numeric
from ..symbolic.quaternion import normalize, rotate_to_body, to_euler
from ..symbolic.scalar import inverse_norm
from .solvers import gauss_newton_step, normal_equations

#: The inputs of the per-sample Functions, in order, after the state (``x``, ``xhat``,
#: ``x_prev``, ``s_prev``, ``s``, as each needs them).
SAMPLE = ("gyr", "acc", "mag", "mag_ok", "dt", "h", "p")


class ModelError(ValueError):
    """A model that cannot be built; the message names the culprit."""


class Built:
    """A checked model's Functions (:mod:`epahrs.toolkit.derive`) and sizes."""

    def __init__(self, model, functions):
        self.model = model
        self.functions = functions
        self.nx, self.nw, self.ns = model.nx, len(model.terms), model.ns
        #: Gauss-Newton steps before the stopping rule may stop: the model's own
        #: (``Model.solver``), else 2, so that the rate of convergence is measured, not
        #: assumed: a lone first step can only be rated as quadratic convergence
        #: (``problem.FIRST_STEP_PRIOR2``), which a robust loss (IRLS) or a residual
        #: strongly nonlinear in a block does not have.
        self.min_iterations = model.min_steps or 2
        #: ``propagate`` can bridge a sample: the predictions read neither acc nor mag.
        self.bridges = "propagate" in functions
        self._numeric = {}

    def __getitem__(self, name):
        return self.functions[name]

    def numeric(self, name):
        """Function ``name`` for numpy arrays (:class:`~epahrs.symbolic.numeric.Numeric`,
        made once): what the Python engines call on every sample."""
        if name not in self._numeric:
            self._numeric[name] = Numeric(self.functions[name])
        return self._numeric[name]


def _sample_symbols(model):
    """The symbols of :data:`SAMPLE`."""
    return [model.gyr, model.acc, model.mag, model.mag_ok, model.dt, model.field, model.p]


def _depends(expr, symbols):
    expr = ca.SX(expr)
    return any(ca.depends_on(expr, s) for s in symbols if s.numel())


def _stack(parts):
    """``parts`` stacked into one column (an empty one for none)."""
    return ca.vertcat(*parts) if parts else ca.SX(0, 1)


def _free_names(expr, allowed):
    """Names of the symbols of ``expr`` that are not the model's."""
    ids = {s.element_hash() for a in allowed for s in ca.symvar(a)}
    return sorted({s.name() for s in ca.symvar(ca.SX(expr)) if s.element_hash() not in ids})


def check(model):
    """Refuse what cannot be built, naming it: no quaternion block, no term, a wrong
    size, a residual that does not depend on the state, a weight or gate that does, a
    prediction that reads the solve's own variables, a foreign symbol (:func:`build`
    then refuses blocks the terms do not determine)."""
    name = f"model {model.name!r}"
    if not any(b.kind == "quaternion" for b in model.blocks):
        raise ModelError(f"{name} has no quaternion block: declare one with model.quaternion()")
    if not model.terms:
        raise ModelError(f"{name} has no residual term: add one with model.term()")
    x, hat, prev = model.stacked("x"), model.stacked("hat"), model.stacked("prev")
    s_prev, s_now = model.stacked("prev", "signals"), model.stacked("now", "signals")
    inputs = [s_prev, *_sample_symbols(model)]
    post = _check_signals(model, name, x, hat, prev, inputs)
    pre_now = [sig.now for sig in model.signals if sig not in post]
    for b in model.blocks:
        pred = ca.SX(b.prediction)
        if pred.shape != (b.size, 1):
            raise ModelError(f"{name}: the prediction of block {b.name!r} has shape {pred.shape}, "
                             f"the block ({b.size}, 1)")
        if _depends(pred, [x, hat, s_now]):
            raise ModelError(f"{name}: the prediction of block {b.name!r} reads a block's x or hat or a signal's "
                             "now; a prediction is made from the previous estimates (.prev)")
        foreign = _free_names(pred, [prev, *inputs])
        if foreign:
            raise ModelError(f"{name}: the prediction of block {b.name!r} uses {foreign[0]!r}, not a symbol "
                             "of this model")
        if b.init is not None:
            init = ca.SX(b.init)
            if init.shape != (b.size, 1):
                raise ModelError(f"{name}: the init of block {b.name!r} has shape {init.shape}, the block "
                                 f"({b.size}, 1)")
            foreign = _free_names(init, [model.acc, model.mag, model.p])
            if foreign:
                raise ModelError(f"{name}: the init of block {b.name!r} uses {foreign[0]!r}: an init is made "
                                 "from the first acc, mag and the parameters")
    for t in model.terms:
        what = f"{name}: term {t.name!r}"
        if t.residual.shape[1] != 1 or t.residual.numel() == 0:
            raise ModelError(f"{what}: the residual must be a column vector, got shape {t.residual.shape}")
        if not ca.depends_on(t.residual, x):
            raise ModelError(f"{what}: the residual does not depend on the state (no block's x in it)")
        foreign = _free_names(t.residual, [x, hat, prev, *pre_now, *inputs])
        if foreign:
            raise ModelError(f"{what}: the residual uses {foreign[0]!r}, not a symbol of this model")
        for label, expr in (("weight", t.weight), ("gate", t.gate)):
            if expr is None:
                continue
            expr = ca.SX(expr)
            if expr.shape != (1, 1):
                raise ModelError(f"{what}: the {label} must be a scalar, got shape {expr.shape}")
            if _depends(expr, [x]):
                raise ModelError(f"{what}: the {label} depends on the state; it must be fixed for the sample "
                                 "(the prediction, the sample, the parameters)")
            foreign = _free_names(expr, [hat, prev, *pre_now, *inputs])
            if foreign:
                raise ModelError(f"{what}: the {label} uses {foreign[0]!r}, not a symbol of this model")
        s = ca.SX.sym("s")
        foreign = _free_names(t.loss.weight(s), [s, model.p])
        if foreign:
            raise ModelError(f"{what}: the loss uses {foreign[0]!r}, not a symbol of this model")
    for out in model.outputs:
        foreign = _free_names(out.expression, [x, model.field, model.p])
        if foreign:
            raise ModelError(f"{name}: output {out.name!r} uses {foreign[0]!r}; an output reads the blocks' x, "
                             "the field and the parameters")


def _check_signals(model, name, x, hat, prev, inputs):
    """Check each signal's init and rule; the signals whose rule runs after the solve
    (:func:`post_solve`)."""
    allowed = [x, hat, prev, *inputs]
    init_allowed = [model.acc, model.mag, model.field, model.p, x]
    for sig in model.signals:
        what = f"{name}: signal {sig.name!r}"
        for label, expr, ok in (("init", sig.init, init_allowed), ("start", sig.start, init_allowed),
                                ("rule", sig.rule, allowed)):
            if expr is None:
                continue
            if expr.shape != (sig.size, 1):
                raise ModelError(f"{what}: the {label} has shape {expr.shape}, the signal ({sig.size}, 1)")
            foreign = _free_names(expr, ok)
            if foreign:
                later = {e.name() for s in model.signals[model.signals.index(sig):] for e in ca.vertsplit(s.now)}
                raise ModelError(f"{what}: the {label} uses {foreign[0]!r}" + (
                    ": a rule reads the now of signals declared before it" if foreign[0] in later else
                    ", not a symbol it may read" + (" (an init reads the first acc, mag, the field, the parameters "
                                                    "and the blocks' x)" if label == "init" else "")))
        allowed.append(sig.now)
    return post_solve(model)


def post_solve(model):
    """The signals whose rule reads the solution (a block's ``x``, or the ``now`` of
    such a signal), so runs after the solve."""
    x, post = model.stacked("x"), []
    for sig in model.signals:
        if _depends(sig.rule, [x, *[s.now for s in post]]):
            post.append(sig)
    return post


def _random_point(model, built, rng):
    """A plausible sample: unit quaternions, the frame's gravity, a unit field."""
    x = rng.normal(size=built.nx)
    for b, sl in zip(model.blocks, model.slices().values()):
        if b.kind == "quaternion":
            x[sl] /= np.linalg.norm(x[sl])
    h = rng.normal(size=3)
    return (x, np.abs(rng.normal(size=built.ns)), rng.normal(size=3) * 0.1, rng.normal(size=3) * 3,
            rng.normal(size=3), 1.0, 0.01, h / np.linalg.norm(h))


def _tangent_names(model):
    """A name for each direction of the tangent space, in the order of ``x``."""
    return [f"{b.name}[{i}]" if b.kind == "vector" else f"{b.name} (rotation {i})"
            for b in model.blocks for i in range(b.dof)]


def normal_matrix_function(model, weights):
    """``H(x, xhat, x_prev, sample…)``: the Gauss-Newton matrix (tangent space) of the
    terms with ``weights`` (one expression per term; symbols become inputs ``w``)."""
    blocks = [(b.kind, b.x) for b in model.blocks]
    H, _ = normal_equations(blocks, [(wt, t.residual, t.loss) for wt, t in zip(weights, model.terms)])
    inputs = [model.stacked("x"), model.stacked("hat"), model.stacked("prev"), model.stacked("prev", "signals"),
              model.stacked("now", "signals"), *_sample_symbols(model)]
    return ca.tril2symm(ca.tril(H)), inputs


def why_singular(model, H, w):
    """Why the Gauss-Newton matrix ``H`` (numbers) with the term weights ``w`` gives no
    step, in words naming the term or block; ``None`` if it is regular."""
    bad = [(t.name, v) for t, v in zip(model.terms, w) if not np.isfinite(v)]
    if bad:
        return f"the weight of term {bad[0][0]!r} is {bad[0][1]:g}"
    if not np.all(np.isfinite(H)):
        return "the Gauss-Newton matrix is not finite"
    vals, vecs = np.linalg.eigh(H)
    if vals[0] > 1e-9 * max(vals[-1], 1e-300):
        return None
    off = [t.name for t, v in zip(model.terms, w) if v == 0]
    return (f"the terms do not determine {_tangent_names(model)[int(np.argmax(np.abs(vecs[:, 0])))]}"
            + (f" (weighted 0 here: {', '.join(off)})" if off else ""))


def check_determined(model, built, p=None, error=ModelError, where=""):
    """Refuse parameters ``p`` (default: the model's defaults) with which the terms
    leave a direction of the state free, or weigh a term by a non-finite number: the
    Gauss-Newton matrix at three random points with every gate on is singular (raises
    ``error`` naming the term or block)."""
    if "check_H" not in built.functions:
        weights = [ca.SX(t.weight) for t in model.terms]
        H, inputs = normal_matrix_function(model, weights)
        built.functions["check_H"] = ca.Function("check_H", inputs, [H, ca.vertcat(*weights)])
    fn = built.functions["check_H"]
    rng = np.random.default_rng(0)
    p = model.defaults() if p is None else p
    for _ in range(3):
        x, sig, gyr, acc, mag, mag_ok, dt, h = _random_point(model, built, rng)
        Hn, w = (np.array(v) for v in fn(x, x, x, sig, sig, gyr, acc, mag, mag_ok, dt, h, p))
        reason = why_singular(model, Hn, w.ravel())
        if reason is None:
            return
    raise error(f"model {model.name!r}{where}: {reason}: give the block a prior or a residual that depends on it"
                if reason.startswith("the terms") else f"model {model.name!r}{where}: {reason}")


def _signal_expressions(model):
    """``(s_mid, s_next, substitute)``: the signals after the rules that run before the
    solve (the others at ``prev``), after all rules (in terms of ``s_mid``'s ``now``
    symbols), and a function that writes an expression's ``now`` of the signals that
    run before the solve as their rules (for the weights, computed before ``s``)."""
    post = post_solve(model)
    nows, exprs = [], []  # the pre-solve rules, each with the earlier ones substituted
    for sig in model.signals:
        if sig not in post:
            exprs.append(ca.substitute(sig.rule, ca.vertcat(*nows), ca.vertcat(*exprs)) if nows else sig.rule)
            nows.append(sig.now)

    def substitute(expr):
        return ca.substitute(ca.SX(expr), ca.vertcat(*nows), ca.vertcat(*exprs)) if nows else ca.SX(expr)

    mid = [substitute(sig.now) if sig not in post else sig.prev for sig in model.signals]
    after = [sig.rule if sig in post else sig.now for sig in model.signals]
    return _stack(mid), _stack(after), substitute


def _bridge_function(model, xhat):
    """The ``propagate`` Function, or None when a prediction reads the accelerometer or
    the magnetometer (they are what is missing) and the block has no bridge rule."""
    x, prev, s_prev = model.stacked("x"), model.stacked("prev"), model.stacked("prev", "signals")
    bridged = []
    for b, sl in zip(model.blocks, model.slices().values()):
        rule = model.bridges.get(b.name)
        bridged.append(xhat[sl] if rule is None else (normalize(rule) if b.kind == "quaternion" else rule))
    x_bridged = ca.vertcat(*bridged)
    if _depends(x_bridged, [model.acc, model.mag]):
        return None
    gate = ca.SX(1) if model.bridge_gate is None else model.bridge_gate
    rules = _stack([model.bridges.get(sig.name, sig.prev) for sig in model.signals])
    allowed = [prev, s_prev, model.gyr, model.dt, model.field, model.p]
    blocks = {b.name: b for b in model.blocks}
    for label, expr, symbols in ([("the bridge gate", gate, allowed)] +
                                 [(f"the bridge of {'block' if k in blocks else 'signal'} {k!r}", v,
                                   allowed if k in blocks else [x, *allowed]) for k, v in model.bridges.items()]):
        foreign = _free_names(expr, symbols)
        if foreign:
            raise ModelError(f"model {model.name!r}: {label} uses {foreign[0]!r}; it reads the blocks' prev"
                             f"{'' if symbols is allowed else ' and bridged x'}, the signals' prev, the gyro, dt, "
                             "the field and the parameters")
    sizes = {item.name: item.size for item in model.blocks + model.signals}
    for name, rule in model.bridges.items():
        if rule.shape != (sizes[name], 1):
            raise ModelError(f"model {model.name!r}: the bridge of {name!r} has shape {rule.shape}, its "
                             f"size ({sizes[name]}, 1)")
    ins = [prev, s_prev, model.gyr, model.dt, model.field, model.p]
    return ca.Function(f"{model.name}_kernel_propagate", ins, [x_bridged, ca.substitute(rules, x, x_bridged), gate],
                       ["x_prev", "s_prev", "gyr", "dt", "h", "p"], ["x", "s", "ok"], {"cse": True})


def build(model):
    """Check ``model`` and derive its Functions: a :class:`Built`."""
    check(model)
    x, hat, prev = model.stacked("x"), model.stacked("hat"), model.stacked("prev")
    s_prev, s_now = model.stacked("prev", "signals"), model.stacked("now", "signals")
    sample = _sample_symbols(model)
    names = list(SAMPLE)
    w = ca.SX.sym("w", len(model.terms))
    fns = {}
    q_block = model.quaternion_block
    # init: TRIAD attitude; the field with the sample's dip (initial.field_from_sample).
    # Without a magnetometer (mag_ok 0): the body's x axis (else y) made horizontal in
    # its place and N's x axis as the field, so the heading starts at zero (VQF's 6D).
    up = -model.gravity * inverse_norm(model.gravity)
    mag0 = ca.if_else(model.mag_ok, model.mag, level_axis(model.acc))
    h0 = ca.if_else(model.mag_ok, field_from_sample(model.acc, mag0, up, model.north), ca.vertcat(1, 0, 0))
    q0 = triad(model.acc, mag0, h0, up)
    x0 = ca.vertcat(*[q0 if b is q_block else ca.SX(b.init) for b in model.blocks])
    s0 = _stack([sig.init for sig in model.signals])
    fns["init"] = ca.Function(f"{model.name}_kernel_init", [model.acc, model.mag, model.mag_ok, model.p],
                              [x0, h0, ca.substitute(s0, ca.vertcat(x, model.field), ca.vertcat(x0, h0))],
                              ["acc", "mag", "mag_ok", "p"], ["x", "h", "s"], {"cse": True})
    q = x[model.slices()[q_block.name]]
    started = _stack([sig.init if sig.start is None else sig.start for sig in model.signals])
    implied = ca.substitute(started, ca.vertcat(model.acc, model.mag, model.mag_ok),
                            ca.vertcat(rotate_to_body(q, -model.gravity), rotate_to_body(q, model.field), 1))
    fns["init_state"] = ca.Function(f"{model.name}_kernel_init_state", [x, model.field, model.p], [implied],
                                    ["x", "h", "p"], ["s"], {"cse": True})
    # init_attitude: a given unit attitude, every other block at its init, all from the
    # sample the attitude implies.
    qa = ca.SX.sym("q", 4)
    sample_of = ca.vertcat(rotate_to_body(qa, -model.gravity), rotate_to_body(qa, model.field))
    xa = ca.vertcat(*[qa if b is q_block else
                      ca.substitute(ca.SX(b.init), ca.vertcat(model.acc, model.mag, model.mag_ok), ca.vertcat(sample_of, 1))
                      for b in model.blocks])
    fns["init_attitude"] = ca.Function(f"{model.name}_kernel_init_attitude", [qa, model.field, model.p],
                                       [xa, ca.substitute(implied, x, xa)], ["q", "h", "p"], ["x", "s"], {"cse": True})
    xhat = ca.vertcat(*[normalize(b.prediction) if b is q_block else ca.SX(b.prediction) for b in model.blocks])
    fns["predict"] = ca.Function(f"{model.name}_kernel_predict", [prev, s_prev, *sample], [xhat],
                                 ["x_prev", "s_prev", *names], ["xhat"], {"cse": True})
    s_mid, s_next, pre = _signal_expressions(model)
    fns["weights"] = ca.Function(f"{model.name}_kernel_weights", [hat, prev, s_prev, *sample],
                                 [pre(ca.vertcat(*[t.gated_weight for t in model.terms])), s_mid],
                                 ["xhat", "x_prev", "s_prev", *names], ["w", "s"], {"cse": True})
    terms = [(w[i], t.residual, t.loss) for i, t in enumerate(model.terms)]
    blocks_next, step2 = gauss_newton_step([(b.kind, b.x) for b in model.blocks], terms)
    solve_in, solve_names = [x, hat, prev, s_prev, s_now, *sample], ["x", "xhat", "x_prev", "s_prev", "s", *names]
    fns["generic_step"] = ca.Function(f"{model.name}_kernel_step", [*solve_in, w], [ca.vertcat(*blocks_next), step2],
                                      [*solve_names, "w"], ["x_next", "step2"], {"cse": True})
    fns["step"] = fns["generic_step"]
    closed_form, n_blocks, n_terms = model.closed_form or (None, 0, 0)
    if closed_form is not None and (n_blocks, n_terms) == (len(model.blocks), len(model.terms)):
        x_next, step2 = (ca.SX(v) for v in closed_form(w))
        if x_next.shape != (x.numel(), 1) or step2.shape != (1, 1):
            raise ModelError(f"model {model.name!r}: the registered step gives shapes {x_next.shape} and "
                             f"{step2.shape}, not ({x.numel()}, 1) and (1, 1)")
        foreign = _free_names(ca.vertcat(x_next, step2), [*solve_in, w])
        if foreign:
            raise ModelError(f"model {model.name!r}: the registered step uses {foreign[0]!r}, not a symbol of this "
                             "model")
        fns["step"] = ca.Function(f"{model.name}_kernel_step", [*solve_in, w], [x_next, step2],
                                  [*solve_names, "w"], ["x_next", "step2"], {"cse": True})
    cost = sum(w[i] * t.loss.rho(ca.sumsqr(t.residual)) for i, t in enumerate(model.terms))
    fns["objective"] = ca.Function(f"{model.name}_objective", [*solve_in, w],
                                   [0.5 * cost / ca.fmax(ca.sum1(w), 1e-12)], [*solve_names, "w"], ["f"])
    fns["correct"] = ca.Function(f"{model.name}_kernel_correct", solve_in, [s_next], solve_names, ["s_next"],
                                 {"cse": True})
    for out in model.outputs:
        fns[f"output_{out.name}"] = ca.Function(f"{model.name}_kernel_output_{out.name}", [x, model.field, model.p],
                                                [out.expression], ["x", "h", "p"], ["out"], {"cse": True})
    qs = ca.SX.sym("q", 4)
    fns["euler"] = ca.Function(f"{model.name}_kernel_euler", [qs], [to_euler(qs)], ["q"], ["rpy"])
    bridged = _bridge_function(model, xhat)
    if bridged is not None:
        fns["propagate"] = bridged
    H, inputs = normal_matrix_function(model, [w[i] for i in range(len(model.terms))])
    fns["normal"] = ca.Function(f"{model.name}_normal", [*inputs, w], [H], [*solve_names, "w"], ["H"])
    built = Built(model, fns)
    check_determined(model, built)
    return built
