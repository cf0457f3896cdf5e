"""A CasADi Function evaluated over many rows in compiled C: the smoother's passes over
a whole log (``engines.smoother``), a million samples in seconds where CasADi's
``map`` from Python spends most of its time converting arrays.

The Function's C (``casadi.CodeGenerator``) and a loop over the rows are compiled into
a shared library (cached by content, as the model libraries are: ``codegen.build``);
each input is an (N, size) array, or one row for every sample (stride 0).
"""

from __future__ import annotations

import ctypes

import casadi as ca
import numpy as np

from ..codegen.build import cached_source, compile_library

_LOOP = """
int {name}_rows(long n, const casadi_real **in, const long *in_stride, casadi_real **out, const long *out_stride,
                casadi_int *iw, casadi_real *w) {{
    const casadi_real *arg[{sz_arg}];
    casadi_real *res[{sz_res}];
    long k;
    int i;
    for (i = 0; i < {sz_arg}; ++i) arg[i] = 0;
    for (i = 0; i < {sz_res}; ++i) res[i] = 0;
    for (k = 0; k < n; ++k) {{
        for (i = 0; i < {n_in}; ++i) arg[i] = in[i] + k * in_stride[i];
        for (i = 0; i < {n_out}; ++i) res[i] = out[i] + k * out_stride[i];
        if ({name}(arg, res, iw, w, 0)) return 1;
    }}
    return 0;
}}
"""


class Rows:
    """``fn`` (an SX Function of dense column inputs and outputs) over rows: call it with
    its inputs by name, each an (N, size) array or a single row (the same for every
    sample); returns ``{output: (N, size)}`` (a matrix output flattened column by column,
    CasADi's order)."""

    def __init__(self, fn):
        ins = fn.sx_in()  # outputs made dense: the generated C writes only a sparse one's nonzeros
        fn = ca.Function(fn.name(), ins, [ca.densify(o) for o in fn.call(ins)], fn.name_in(), fn.name_out(),
                         {"cse": True})
        self.fn = fn
        self.names_in, self.names_out = fn.name_in(), fn.name_out()
        self.size_in = [fn.numel_in(i) for i in range(fn.n_in())]
        self.size_out = [fn.numel_out(i) for i in range(fn.n_out())]
        name = fn.name()
        gen = ca.CodeGenerator(f"{name}_rows", {"casadi_int": "long", "with_header": False})
        gen.add(fn)
        text = gen.dump() + _LOOP.format(name=name, sz_arg=max(fn.sz_arg(), 1), sz_res=max(fn.sz_res(), 1),
                                         n_in=fn.n_in(), n_out=fn.n_out())
        path = cached_source(f"{name}_rows", text)
        self._lib = ctypes.CDLL(compile_library([path], ["-O2", "-w"], f"{name}_rows", None))
        self._fn = getattr(self._lib, f"{name}_rows")
        self._fn.restype = ctypes.c_int
        self._iw = np.zeros(max(fn.sz_iw(), 1), dtype=np.int64)
        self._w = np.zeros(max(fn.sz_w(), 1))

    def __call__(self, **inputs):
        n = None
        arrays, strides = [], []
        for name, size in zip(self.names_in, self.size_in):
            a = np.ascontiguousarray(inputs[name], dtype=float)
            if a.ndim == 1 and size == 1 and a.size != 1:  # N scalars
                a = a[:, None]
            if a.ndim == 2 and a.shape[1] == size:
                rows = a.shape[0]
                if n is None:
                    n = rows
                elif rows != n:
                    raise ValueError(f"{self.fn.name()}: input {name!r} has {rows} rows, not {n}")
                strides.append(size)
            elif a.size == size:
                a = a.ravel()
                strides.append(0)
            else:
                raise ValueError(f"{self.fn.name()}: input {name!r} of shape {a.shape}, expected (N, {size})")
            arrays.append(a)
        n = 1 if n is None else n
        outs = [np.empty((n, size)) for size in self.size_out]
        ptr = ctypes.POINTER(ctypes.c_double)
        ins = (ptr * len(arrays))(*[a.ctypes.data_as(ptr) for a in arrays])
        res = (ptr * len(outs))(*[o.ctypes.data_as(ptr) for o in outs])
        status = self._fn(ctypes.c_long(n), ins, (ctypes.c_long * len(strides))(*strides), res,
                          (ctypes.c_long * len(outs))(*self.size_out), self._iw.ctypes.data_as(ctypes.c_void_p),
                          self._w.ctypes.data_as(ptr))
        if status:
            raise RuntimeError(f"{self.fn.name()}: evaluation failed")
        return dict(zip(self.names_out, outs))
