"""The generated C, compiled and driven through ctypes: a model's library
(:class:`CModel`, the built-in's ``generated_c/`` included), the torque estimator's
(:class:`CTorqueEstimator`), what their drivers share (:class:`CApi`), and
:func:`external_kernel`, a generated kernel loaded as a CasADi Function
(``casadi.external``) to compare it output by output with its source.

The structs and signatures come from the model's declaration (its parameters, its
blocks): the same that ``codegen.generate`` writes into ``NAME.h``; the libraries are
built by ``codegen.build``.
"""

from __future__ import annotations

import ctypes

import casadi as ca
import numpy as np

from ..codegen.build import build, build_torque
from .estimator import run_updates

STATUS = {0: "ok", -1: "NULL argument", -2: "gyro sample not finite (or over range, in propagate)",
          -3: "accelerometer sample not finite or zero", -4: "magnetometer sample not finite or zero",
          -5: "dt not finite, <= 0, or so long the gyro turns more than 2 pi", -6: "non-finite or invalid result",
          -7: "config field out of range"}


def external_kernel(name, lib):
    """A generated double kernel as a CasADi Function (``lib`` from
    :func:`build_kernels_for_casadi`)."""
    return ca.external(name, lib)


class CApi:
    """What the ctypes drivers of a generated library share (``lib``, ``state``,
    ``c_config``, ``c_real`` and ``samples`` theirs): vectors in the build's precision,
    a status code as a ``ValueError`` naming it, ``PREFIX_update`` (``PREFIX_update_imu``),
    ``PREFIX_propagate``; ``prefix`` the library's C names' (``codegen.text.c_prefixed``)."""

    prefix = "epahrs"

    def _fn(self, name):
        """The library's function ``PREFIX_name``."""
        return getattr(self.lib, f"{self.prefix}_{name}")

    def _vec(self, v, n):
        """``v`` as a C array of ``n`` reals; ``None`` as ``NULL``."""
        return None if v is None else (self.c_real * n)(*np.asarray(v, dtype=float).ravel()[:n])

    def _check(self, status, what):
        if status != 0:
            raise ValueError(f"{what}: {STATUS.get(status, status)} (C status {status})")

    def update(self, gyr, acc, mag, dt):
        """``PREFIX_update``; ``mag`` None: ``PREFIX_update_imu``, the same estimate."""
        if mag is None:
            status = self._fn("update_imu")(self.state, self.c_config, self._vec(gyr, 3), self._vec(acc, 3),
                                            self.c_real(dt))
        else:
            status = self._fn("update")(self.state, self.c_config, self._vec(gyr, 3), self._vec(acc, 3),
                                        self._vec(mag, 3), self.c_real(dt))
        self._check(status, f"sample {self.samples}")
        self.samples += 1
        return self.estimate

    def propagate(self, gyr, dt):
        """``PREFIX_propagate``: the sample bridged by the gyro alone."""
        status = self._fn("propagate")(self.state, self.c_config, self._vec(gyr, 3), self.c_real(dt))
        self._check(status, f"sample {self.samples}")
        self.samples += 1
        return self.estimate


class CTorqueEstimator:
    """The generated torque estimator (``epahrs_torque_*``) through ctypes."""

    def __init__(self, real="double", lib=None, order=None):
        from ..symbolic.torque import default_estimator

        self.order = order or default_estimator().order
        r = ctypes.c_double if real == "double" else ctypes.c_float
        self.c_real = r

        class State_(ctypes.Structure):
            _fields_ = [("s", r * self.order)]

        self.lib = ctypes.CDLL(lib or build_torque(real))
        self.lib.epahrs_torque_init.argtypes = [ctypes.POINTER(State_)]
        self.lib.epahrs_torque_init.restype = None
        self.lib.epahrs_torque_step.argtypes = [ctypes.POINTER(State_), r, r]
        self.lib.epahrs_torque_step.restype = r
        self.state = State_()
        self.lib.epahrs_torque_init(self.state)

    def step(self, gamma_lz, gamma_mot):
        return float(self.lib.epahrs_torque_step(self.state, self.c_real(gamma_lz), self.c_real(gamma_mot)))

    def run(self, gamma_lz, gamma_mot):
        self.lib.epahrs_torque_init(self.state)
        return np.array([self.step(a, b) for a, b in zip(gamma_lz, gamma_mot)])


class CModel(CApi):
    """The model's generated C (``NAME_init``, ``NAME_update``, the getters) with the
    methods of :class:`~epahrs.engines.ModelEstimator`; ``params``: ``{name: value}``
    over the defaults."""

    def __init__(self, model, real="double", params=None, lib=None):
        if real not in ("double", "float"):
            raise ValueError(f"real must be 'double' or 'float', got {real!r}")
        self.model, self.real, self.prefix = model, real, model.name
        r = self.c_real = ctypes.c_double if real == "double" else ctypes.c_float
        self.dtype = np.float64 if real == "double" else np.float32
        self.nx, self.ns = model.nx, model.ns
        self.lib = ctypes.CDLL(lib or build(model, real))
        self._fn("batch_nc").restype = ctypes.c_long
        nc = self._fn("batch_nc")()  # from the library: no symbolic work on the C engine's path

        class Config_(ctypes.Structure):
            _fields_ = [(p.name, r) for p in model.parameters]

        class State_(ctypes.Structure):
            _fields_ = [("x", r * self.nx), ("s", r * max(self.ns, 1)), ("h", r * 3), ("c", r * nc),
                        ("c_dt", r), ("iterations", ctypes.c_int), ("samples", ctypes.c_ulong)]

        vec, st, cf = ctypes.POINTER(r), ctypes.POINTER(State_), ctypes.POINTER(Config_)
        for fn, args in (("init", [st, cf, vec, vec]), ("init_state", [st, cf, vec, vec]),
                         ("init_attitude", [st, cf, vec, vec]),
                         ("update", [st, cf, vec, vec, vec, r]), ("update_imu", [st, cf, vec, vec, r]),
                         ("propagate", [st, cf, vec, r]), ("config_check", [cf]), ("config_default", [cf])):
            self._fn(fn).argtypes = args
            self._fn(fn).restype = None if fn == "config_default" else ctypes.c_int
        arr = np.ctypeslib.ndpointer(self.dtype, flags="C_CONTIGUOUS")
        self._fn("batch_log").argtypes = [st, cf, ctypes.c_long, np.ctypeslib.ndpointer(np.float64), arr, arr, arr,
                                          ctypes.POINTER(ctypes.c_double), arr, arr,
                                          np.ctypeslib.ndpointer(np.int8, flags="C_CONTIGUOUS")]
        self._fn("batch_log").restype = ctypes.c_long
        for name in [b.name for b in model.blocks] + [g.name for g in model.signals] + ["euler"]:
            self._fn(f"get_{name}").argtypes = [st, vec]
            self._fn(f"get_{name}").restype = None
        for out in model.outputs:
            self._fn(f"get_{out.name}").argtypes = [st, cf, vec]
            self._fn(f"get_{out.name}").restype = None
        self._fn("batch_outputs").argtypes = [cf, arr, ctypes.c_long, arr, arr]
        self._fn("batch_outputs").restype = ctypes.c_long
        self.state, self.c_config = State_(), Config_()
        values = self.params = model.param_vector(params)
        for p, v in zip(model.parameters, values):
            setattr(self.c_config, p.name, float(v))
        self.samples = 0

    def snapshot(self):
        """The state, for :meth:`restart`."""
        return bytes(self.state)

    def restart(self, snapshot, signals):
        """Start again from a :meth:`snapshot`, the ``signals`` (``{name: value}``) set."""
        ctypes.memmove(ctypes.addressof(self.state), snapshot, len(snapshot))
        slices = self.model.slices("signals")
        for name, value in signals.items():
            self.state.s[slices[name]] = [float(v) for v in np.ravel(value)]
        self.samples = 0
        return self

    def init(self, acc=None, mag=None, x=None, h=None, q=None):
        """``NAME_init`` from a sample (``mag=None``: ``NULL``, no magnetometer),
        ``NAME_init_state`` from ``x`` and ``h``, or ``NAME_init_attitude`` from ``q`` and
        ``h``."""
        if q is not None and h is not None:
            status = self._fn("init_attitude")(self.state, self.c_config, self._vec(q, 4), self._vec(h, 3))
        elif x is not None and h is not None:
            status = self._fn("init_state")(self.state, self.c_config, self._vec(x, self.nx), self._vec(h, 3))
        elif acc is not None:
            status = self._fn("init")(self.state, self.c_config, self._vec(acc, 3), self._vec(mag, 3))
        else:
            raise ValueError("init needs an acc sample (and mag, unless there is none), x and h, or q and h")
        self._check(status, f"{self.prefix}_init")
        self.samples = 0
        return self

    def run(self, gyr, acc, mag, dt, progress=None):
        """N updates (``dt`` a scalar or N values): a :class:`~epahrs.engines.estimator.Run`."""
        return run_updates(self, gyr, acc, mag, dt, progress)

    #: Samples per call of the batch entry point: the progress callback's step.
    BATCH_CHUNK = 100_000

    def run_log(self, t, gyr, acc, mag, progress=None, signals=()):
        """Samples 1… of a log by the rule of ``epahrs run`` in C (``NAME_batch_log``:
        updated, else bridged by the gyro, else skipped with the estimate carried forward;
        ``dt`` from the times ``t``), the same as per-sample calls. Returns ``(x (N, nx),
        {signal: (N, size)} of the names in ``signals``, outcome (N,))``, 0 updated, 1
        bridged, 2 skipped; row 0 the start. The signals are kept a chunk at a time, so a
        long log holds only those asked for."""
        n = len(t)
        t = np.ascontiguousarray(t, dtype=np.float64)
        x = np.empty((n, self.nx), self.dtype)
        slices = self.model.slices("signals")
        unknown = [name for name in signals if name not in slices]
        if unknown:
            raise ValueError(f"model {self.model.name!r} has no signal {unknown[0]!r}: {sorted(slices)}")
        kept = {name: np.empty((n, slices[name].stop - slices[name].start), self.dtype) for name in signals}
        chunk = np.empty((min(self.BATCH_CHUNK, max(n - 1, 1)), max(self.ns, 1)), self.dtype)
        outcome = np.zeros(n, np.int8)
        x[0] = self.estimate
        for name in signals:
            kept[name][0] = self.state.s[slices[name]]
        t_last = ctypes.c_double(t[0])
        for start in range(1, n, self.BATCH_CHUNK):
            end = min(n, start + self.BATCH_CHUNK)
            rows = [np.ascontiguousarray(np.asarray(v, dtype=float)[start:end], dtype=self.dtype) for v in (gyr, acc, mag)]
            self._fn("batch_log")(self.state, self.c_config, end - start, t[start:end], *rows, ctypes.byref(t_last),
                                  x[start:end], chunk, outcome[start:end])
            for name in signals:
                kept[name][start:end] = chunk[:end - start, slices[name]]
            if progress is not None:
                progress(end)
        self.samples += n - 1
        return (x.astype(float, copy=False), {k: v.astype(float, copy=False) for k, v in kept.items()}, outcome)

    def block(self, name):
        """``NAME_get_<name>`` of a block (or a signal, or ``euler``)."""
        size = {b.name: b.size for b in self.model.blocks + self.model.signals}.get(name) if name != "euler" else 3
        if size is None:
            raise ValueError(f"model {self.model.name!r} has no block {name!r}")
        out = (self.c_real * size)()
        self._fn(f"get_{name}")(self.state, out)
        return np.array(out[:], dtype=float)

    @property
    def estimate(self):
        return np.array(self.state.x[:], dtype=float)

    @property
    def h(self):
        """The unit reference field in N in use."""
        return np.array(self.state.h[:], dtype=float)

    def output(self, name):
        """``NAME_get_<name>(state, config, out)`` of an output."""
        return self.output_rows(self.estimate[None, :], (name,))[name][0]

    def output_rows(self, x, names=None):
        """``{name: (N, size)}``: the outputs ``names`` (default: all) at the estimates
        ``x`` (N rows) with this state's field, through the getters in one C call
        (``NAME_batch_outputs``)."""
        sizes = {out.name: out.size for out in self.model.outputs}
        names = sorted(sizes) if names is None else names
        for name in names:
            if name not in sizes:
                raise ValueError(f"model {self.model.name!r} has no output {name!r}: {sorted(sizes)}")
        x = np.ascontiguousarray(np.atleast_2d(np.asarray(x, dtype=float)), dtype=self.dtype)
        out = np.empty((len(x), max(sum(sizes.values()), 1)), self.dtype)
        if sizes:
            self._fn("batch_outputs")(self.c_config, np.ascontiguousarray(self.state.h[:], dtype=self.dtype),
                                      len(x), x, out)
        rows, at = {}, 0
        for o in self.model.outputs:
            rows[o.name] = out[:, at:at + o.size].astype(float)
            at += o.size
        return {name: rows[name] for name in names}

    def signal(self, name):
        """``NAME_get_<name>`` of a signal."""
        if name not in {g.name for g in self.model.signals}:
            raise ValueError(f"model {self.model.name!r} has no signal {name!r}")
        return self.block(name)

    @property
    def quaternion(self):
        return self.block(self.model.quaternion_block.name)

    @property
    def euler(self):
        return self.block("euler")

    @property
    def iterations(self):
        return int(self.state.iterations)

    def config_check(self):
        return int(self._fn("config_check")(self.c_config))
