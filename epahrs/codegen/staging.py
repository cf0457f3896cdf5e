"""A model's update split into the kernels of its C library by what each part reads
(DESIGN §12): nothing is marked by hand.

The Functions of ``derive.build`` say what one update computes; here each part moves
to the earliest kernel that has its inputs (``casadi.extract_parametric``):

- ``constants(dt, h, p) → c``: what depends only on ``Δt``, the field and the
  parameters (the decays ``e^(−Δt/τ)``, the weights of time constants, the frame's
  axes). The C update computes it only when ``Δt`` changes and keeps it in the state;
- ``measure(x_prev, s_prev, sample, c) → (xhat, k, w, s)``: the prediction, the
  terms' weights, the signals after the rules that run before the solve, and ``k``,
  what the step and ``correct`` read that does not depend on the solution (for the
  built-in model: its measurement, the measured north, the propagated attitude);
- ``step(x, k, …) → (x_next, step2)``: one Gauss-Newton step, per iteration only what
  depends on the iterate;
- ``correct(x, k, …) → s_post``: the signals whose rules read the solution
  (``derive.post_solve``), stacked.

A weight or a value of ``k`` that ``measure`` always gives as the same number (a
prior's weight 1) is written into ``step`` and ``correct`` as that number
(:func:`_folded`). ``measure_imu``, ``step_imu`` and ``correct_imu`` are the same
three for a sample without a magnetometer reading (``mag_ok`` 0, ``mag`` 0 written in):
the magnetometer's rules and terms drop out, so the 6D update is cheaper than the 9D
one. Each keeps the inputs of its 9D kernel, so the C calls either set alike.

``sample`` is ``gyr, acc, mag, mag_ok, dt, h, p``: a kernel keeps the inputs its
expressions still read.
"""

from __future__ import annotations

import casadi as ca

from ..toolkit.derive import SAMPLE, _depends, _stack, post_solve


class Staged:
    """The kernels (``functions``, named as above) and the sizes the C needs: ``nc``
    constants, ``nk`` per-sample values of the step, and ``post``, the ``(offset,
    size)`` runs of the signals that ``correct`` writes, in the order it stacks them."""

    def __init__(self, functions, nc, nk, post):
        self.functions, self.nc, self.nk, self.post = functions, nc, nk, post

    def __getitem__(self, name):
        return self.functions[name]


def _outputs(fn, symbols):
    """``fn``'s outputs as expressions of the model's own symbols."""
    out = fn(**{name: symbols[name] for name in fn.name_in()})
    return [ca.SX(out[name]) for name in fn.name_out()]


def divisions(expr):
    """How many divisions (``a/b`` and ``1/b``) evaluating ``expr`` takes."""
    fn = ca.Function("f", ca.symvar(expr), [expr])
    return sum(fn.instruction_id(i) in (ca.OP_DIV, ca.OP_INV) for i in range(fn.n_instructions()))


def _inverted(out, syms, values):
    """A hoisted value that the expressions only divide by is kept as its inverse, so
    that each use is a product (CasADi writes ``(1/t)·b`` as ``b/t``: the decays
    ``e^(−Δt/τ)``). One value at a time: kept inverted where that takes fewer divisions."""
    syms, values = list(syms), list(values)
    for i, sym in enumerate(syms):
        z = ca.SX.sym(sym.name())
        trial = ca.substitute(out, sym, 1 / z)
        if divisions(trial) < divisions(out):
            out, syms[i], values[i] = trial, z, 1 / values[i]
    return out, syms, values


def _hoist(exprs, par, prefix):
    """``(exprs', symbols, values)``: ``exprs`` with their parts that read only ``par``
    replaced by new symbols, each part once (``casadi.cse`` first; :func:`_inverted`)."""
    sizes = [e.numel() for e in exprs]
    merged = ca.cse(ca.vertcat(*exprs)) if exprs else ca.SX(0, 1)
    out, syms, values = _inverted(*ca.extract_parametric(merged, par, {"prefix": prefix}))
    split, at = [], 0
    for n in sizes:
        split.append(out[at:at + n])
        at += n
    return split, _stack(syms), _stack(values)


def stage(model):
    """The staged kernels of ``model`` (:class:`Staged`), cached with its derived
    Functions."""
    if "staged" not in model.derived:
        model.derived["staged"] = _stage(model)
    return model.derived["staged"]


def _stage(model):
    built = model.build()
    x, hat, prev = model.stacked("x"), model.stacked("hat"), model.stacked("prev")
    s_prev, s_now = model.stacked("prev", "signals"), model.stacked("now", "signals")
    sample = [model.gyr, model.acc, model.mag, model.mag_ok, model.dt, model.field, model.p]
    w = ca.SX.sym("w", built.nw)
    symbols = dict(x=x, xhat=hat, x_prev=prev, s_prev=s_prev, s=s_now, w=w, **dict(zip(SAMPLE, sample)))
    # Per sample: what the step and correct read that does not depend on the solution x.
    s_next = _outputs(built["correct"], symbols)[0]
    post, runs = post_solve(model), []
    for sig, sl in zip(model.signals, model.slices("signals").values()):
        if sig in post:
            runs.append((sl.start, sig.size))
    # correct runs once: its parts that read this sample's signals stay in it (they read
    # s), the rest (the propagated attitude, for one) come from measure.
    s_mid_in = ca.SX.sym("s_mid", s_now.numel())
    s_post = ca.substitute(_stack([s_next[start:start + size] for start, size in runs]), s_now, s_mid_in)
    (x_next, step2, s_post), k, k_values = _hoist([*_outputs(built["step"], symbols), s_post],
                                                  [hat, prev, s_prev, s_now, *sample, w], "k_")
    s_post = ca.substitute(s_post, s_mid_in, s_now)
    xhat = _outputs(built["predict"], symbols)[0]
    w_expr, s_mid = _outputs(built["weights"], symbols)
    w_expr, s_mid = (ca.substitute(e, hat, xhat) for e in (w_expr, s_mid))
    k_values = ca.substitute(ca.substitute(k_values, ca.vertcat(w, s_now), ca.vertcat(w_expr, s_mid)), hat, xhat)
    # Per Δt: what depends only on Δt, the field and the parameters.
    (xhat, w_expr, s_mid, k_values, x_next, step2, s_post), c, c_values = _hoist(
        [xhat, w_expr, s_mid, k_values, x_next, step2, s_post], [model.dt, model.field, model.p], "c_")
    # A value of k that is now one constant (or input) is read from there.
    copies = [i for i in range(k.numel()) if k_values[i].is_symbolic()]
    keep = [i for i in range(k.numel()) if i not in copies]
    if copies:
        at = ca.vertcat(*[k[i] for i in copies])
        by = ca.vertcat(*[k_values[i] for i in copies])
        x_next, step2, s_post = (ca.substitute(e, at, by) for e in (x_next, step2, s_post))
        k, k_values = _stack([k[i] for i in keep]), _stack([k_values[i] for i in keep])
    name, inputs = model.name, dict(x=x, k=k, xhat=hat, x_prev=prev, s_prev=s_prev, s=s_now, w=w, c=c,
                                    **dict(zip(SAMPLE, sample)))

    fns = {"constants": ca.Function(f"{name}_kernel_constants", [model.dt, model.field, model.p], [c_values],
                                    ["dt", "h", "p"], ["c"], {"cse": True})}
    # xhat and k first: fewer values live at once (the built-in's measure kernel takes
    # 200 B of M4F stack so, 224 B with w and s before k).
    per_sample = dict(measure=([xhat, k_values, w_expr, s_mid], ["xhat", "k", "w", "s"]),
                      step=([x_next, step2], ["x_next", "step2"]), correct=([s_post], ["s_post"]))
    used = {what: [n for n, v in inputs.items() if any(_depends(o, [v]) for o in outs)]
            for what, (outs, _) in per_sample.items()}
    no_mag = {"mag": ca.DM.zeros(model.mag.numel()), "mag_ok": ca.DM(0)}
    for suffix, fixed in (("", {}), ("_imu", no_mag)):
        for what, outs in _folded(per_sample, inputs, fixed).items():
            fns[what + suffix] = ca.Function(f"{name}_kernel_{what}{suffix}", [inputs[n] for n in used[what]], outs,
                                             used[what], per_sample[what][1], {"cse": True})
    return Staged(fns, c.numel(), k.numel(), runs)


def _folded(per_sample, inputs, fixed):
    """``{kernel: outputs}`` of ``measure``, ``step`` and ``correct`` with the inputs
    ``fixed`` (``{name: value}``) written in, and each weight ``w`` and value of ``k``
    that ``measure`` then gives as a number written into ``step`` and ``correct``."""
    at = [inputs[n] for n in fixed]
    by = [ca.SX(v) for v in fixed.values()]

    def put(exprs):
        return [ca.substitute(e, ca.vertcat(*at), ca.vertcat(*by)) if at else e for e in exprs]

    measure = put(per_sample["measure"][0])
    values = dict(zip(per_sample["measure"][1], measure))
    for name in ("k", "w"):
        for i in range(values[name].numel()):
            if values[name][i].is_constant():
                at.append(inputs[name][i])
                by.append(values[name][i])
    return {"measure": measure, "step": put(per_sample["step"][0]), "correct": put(per_sample["correct"][0])}
