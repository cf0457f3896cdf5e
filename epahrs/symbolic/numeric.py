"""CasADi Functions evaluated on numpy arrays, by their inputs' names, through buffers.

A ``casadi.Function`` called from Python turns every numpy argument into a ``DM`` and
every result back: for the built-in's Gauss-Newton step (13 inputs, 880 instructions)
that is 0.5 ms a call, where the evaluation is 9 µs. :class:`Numeric` evaluates the same
Function on arrays it owns (``Function.buffer``), so a call costs the copies in and out.

>>> step = Numeric(built["step"])                      # doctest: +SKIP
>>> out = step(x=x, w=w, **sample)                     # doctest: +SKIP
>>> out["x_next"]                                      # doctest: +SKIP
"""

import casadi as ca
import numpy as np


class Numeric:
    """``f`` called on numpy arrays: ``Numeric(f)(name=value, ...)`` (or its inputs in
    order) is ``{output name: array}``, the values of ``f(name=value, ...)`` (dense; a
    scalar as a 0-d array, a column as 1-D, a matrix as 2-D). An input not given is
    ``f``'s default for it, as in a call of ``f``; an unknown name or a value of another
    size raises ``TypeError`` naming the input."""

    def __init__(self, f):
        self._default = {f.name_in(i): f.default_in(i) for i in range(f.n_in())}
        if not all(f.sparsity_in(i).is_dense() for i in range(f.n_in())) or \
                not all(f.sparsity_out(i).is_dense() for i in range(f.n_out())):
            ins = [ca.MX.sym(f.name_in(i), f.size1_in(i), f.size2_in(i)) for i in range(f.n_in())]
            f = ca.Function(f.name(), ins, [ca.densify(o) for o in f.call(ins)], f.name_in(), f.name_out())
        self.function = f
        self._buffer, self._eval = f.buffer()
        self._in = {f.name_in(i): np.zeros(f.numel_in(i)) for i in range(f.n_in())}
        self._out = {f.name_out(i): np.zeros(f.numel_out(i)) for i in range(f.n_out())}
        self._shape = {f.name_out(i): () if f.numel_out(i) == 1 else (f.size1_out(i),) if f.size2_out(i) == 1
                       else f.size_out(i) for i in range(f.n_out())}
        for i, arr in enumerate(self._in.values()):
            self._buffer.set_arg(i, memoryview(arr))
        for i, arr in enumerate(self._out.values()):
            self._buffer.set_res(i, memoryview(arr))

    def __call__(self, *args, **given):
        if len(args) > len(self._in):
            raise TypeError(f"{self.function.name()} takes {len(self._in)} inputs, got {len(args)}")
        given.update(zip(self._in, args))
        unknown = given.keys() - self._in.keys()
        if unknown:
            raise TypeError(f"{self.function.name()} has no input {sorted(unknown)}: {list(self._in)}")
        for name, arr in self._in.items():
            value = given.get(name, _MISSING)
            if value is _MISSING:
                arr[:] = self._default[name]
                continue
            try:  # a vector of its size, a row, or a scalar for every entry
                arr[:] = value
            except (ValueError, TypeError):  # a column or a matrix: its entries column by column
                value = np.asarray(value, dtype=float)
                if value.size != arr.size:
                    raise TypeError(f"{self.function.name()}: input {name!r} has {arr.size} values, got shape "
                                    f"{value.shape}") from None
                arr[:] = value.ravel(order="F")
        self._eval()
        return {name: arr.reshape(self._shape[name], order="F").copy() for name, arr in self._out.items()}


_MISSING = object()
