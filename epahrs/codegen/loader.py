"""Build the generated C with the system compiler and load it back into Python.

- :func:`build` compiles ``generated_c`` (double or float) into a shared library.
- :class:`CEstimator` drives the C API (``epahrs_init``, ``epahrs_update``, getters)
  through ctypes, with the same methods as the Python :class:`~epahrs.Estimator`.
- :func:`external_kernel` loads a generated kernel as a CasADi Function
  (``casadi.external``), to compare it output by output with its source.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess

import casadi as ca
import numpy as np

from ..config import PRESETS, Config, spline_n
from ..parameters import RUNTIME
from ..symbolic.dynamics import CONSTANTS, state_layout

WARNINGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic"]
STATUS = {0: "ok", -1: "NULL argument", -2: "gyro sample not finite (or over range, in propagate)",
          -3: "accelerometer sample not finite or zero", -4: "magnetometer sample not finite or zero",
          -5: "dt not finite, <= 0, or so long the gyro turns more than 2 pi", -6: "non-finite or invalid result",
          -7: "config field out of range"}


def run_tool(cmd, **kw):
    """``subprocess.run`` of a build or measurement tool, its output captured;
    ``RuntimeError`` with the tail of that output if it fails."""
    res = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, **kw)
    if res.returncode != 0:
        raise RuntimeError(f"{os.path.basename(str(cmd[0]))} failed (exit {res.returncode}):\n"
                           f"{(res.stdout + res.stderr)[-3000:]}")
    return res


def compiler():
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    if not cc:
        raise RuntimeError("no C compiler found: install one (Debian: apt-get install gcc) or set CC; "
                           "the python engine (--engine python) needs none")
    return cc


def c_compiler_available():
    """A C compiler is on the path (or named by ``CC``)."""
    return bool(os.environ.get("CC") or any(shutil.which(cc) for cc in ("cc", "gcc", "clang")))


def cache_dir():
    """The per-user cache of generated and compiled C: ``$EPAHRS_CACHE``, else
    ``$XDG_CACHE_HOME/epahrs`` or ``~/.cache/epahrs``."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.environ.get("EPAHRS_CACHE") or os.path.join(base, "epahrs")


def _package_digest():
    """A hash of the package's own files: what the generated C is made from."""
    digest = hashlib.sha256()
    top = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    for folder, _, names in sorted(os.walk(top)):
        for name in sorted(names):
            if name.endswith((".py", ".in", ".c", ".h", ".ld", ".md")) or name in ("Makefile", "CMakeLists.txt"):
                with open(os.path.join(folder, name), "rb") as fh:
                    digest.update(name.encode() + fh.read())
    return digest.hexdigest()[:16]


def default_source_dir():
    """The committed ``generated_c/`` next to the package in a checkout, else the one
    generated from the installed package into :func:`cache_dir` (once per version of
    the package's files)."""
    here = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))),
                        "generated_c")
    if os.path.isfile(os.path.join(here, "include", "epahrs.h")):
        return here
    out = os.path.join(cache_dir(), f"generated_c_{_package_digest()}")
    if not os.path.isfile(os.path.join(out, "include", "epahrs.h")):
        from .generate import generate  # the generator and what it needs, only when it runs

        generate(out)
    return out


def _compile(files, flags, tag, build_dir, headers=()):
    """Compile ``files`` into a shared library named by the sources' hash (cached)."""
    digest = hashlib.sha256(" ".join(flags).encode())
    for path in [*files, *headers]:
        with open(path, "rb") as fh:
            digest.update(fh.read())
    build_dir = build_dir or os.path.join(cache_dir(), "build")
    os.makedirs(build_dir, exist_ok=True)
    lib = os.path.join(build_dir, f"lib{tag}_{digest.hexdigest()[:16]}.so")
    if not os.path.exists(lib):
        tmp = lib + f".{os.getpid()}.tmp"
        res = subprocess.run([compiler(), *flags, "-fPIC", "-shared", *files, "-lm", "-o", tmp],
                             capture_output=True, text=True)
        if res.returncode != 0:
            raise RuntimeError(f"compiling the generated C ({tag}) failed:\n{res.stderr}")
        os.replace(tmp, lib)
    return lib


#: The batch entry points compiled beside the generated C (not part of it).
BATCH_SOURCE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "batch.c")


def build(real="double", source_dir=None, build_dir=None, opt="-O2"):
    """Compile the C API, the kernels and the batch entry points (``batch.c``) into a
    shared library; returns its path.

    Compiled with the project's warning flags (``-Werror``), plus
    ``-Wdouble-promotion`` for float. Cached by the sources' hash.
    """
    if real not in ("double", "float"):
        raise ValueError(f"real must be 'double' or 'float', got {real!r}")
    src = source_dir or default_source_dir()
    files = [os.path.join(src, "src", name) for name in
             ("epahrs.c", f"epahrs_kernels_{real}.c", "epahrs_torque.c", f"epahrs_torque_kernels_{real}.c")]
    files.append(BATCH_SOURCE)
    flags = WARNINGS + [opt, "-I" + os.path.join(src, "include"), "-I" + os.path.join(src, "src")]
    if real == "float":
        flags += ["-DEPAHRS_FLOAT", "-Wdouble-promotion"]
    headers = [os.path.join(src, "include", h) for h in ("epahrs.h", "epahrs_torque.h")]
    return _compile(files, flags, f"epahrs_{real}", build_dir, headers=headers)


def build_kernels_for_casadi(source_dir=None, build_dir=None):
    """The double kernels alone, with ``casadi_int`` as CasADi's own ``long long``, so
    that ``casadi.external`` can load them (same arithmetic as the product build)."""
    src = source_dir or default_source_dir()
    return _compile([os.path.join(src, "src", "epahrs_kernels_double.c")],
                    ["-O2", "-Dcasadi_int=long long"], "epahrs_kernels_casadi", build_dir)


def external_kernel(name, lib=None):
    """A generated double kernel as a CasADi Function (see
    :func:`build_kernels_for_casadi`)."""
    return ca.external(name, lib or build_kernels_for_casadi())


class CApi:
    """What the ctypes drivers of a generated library share (``lib``, ``state``,
    ``c_config``, ``c_real`` and ``samples`` theirs): vectors in the build's precision,
    a status code as a ``ValueError`` naming it, ``PREFIX_update``, ``PREFIX_propagate``; ``prefix`` the
    library's C names' (``codegen.generate.c_prefixed``)."""

    prefix = "epahrs"

    def _fn(self, name):
        """The library's function ``PREFIX_name``."""
        return getattr(self.lib, f"{self.prefix}_{name}")

    def _vec(self, v, n):
        return (self.c_real * n)(*np.asarray(v, dtype=float).ravel()[:n])

    def _check(self, status, what):
        if status != 0:
            raise ValueError(f"{what}: {STATUS.get(status, status)} (C status {status})")

    def update(self, gyr, acc, mag, dt):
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


class CEstimator(CApi):
    """The generated C estimator, driven through ctypes (same API as ``Estimator``)."""

    def __init__(self, config="default", real="double", lib=None):
        if isinstance(config, str):
            config = PRESETS[config] if config in PRESETS else None
        if not isinstance(config, Config):
            raise ValueError(f"config must be a Config or one of {sorted(PRESETS)}")
        if config.spline_n != spline_n():
            raise ValueError(f"the C build has spline_n = {spline_n()}, the config {config.spline_n}")
        self.config, self.real = config, real
        self.c_real = ctypes.c_double if real == "double" else ctypes.c_float
        self.dtype = np.float64 if real == "double" else np.float32
        self.layout, ns = state_layout(config.spline_n)
        r = self.c_real

        class Config_(ctypes.Structure):
            _fields_ = [(p.name, ctypes.c_int if p.c_type == "int" else r) for p in RUNTIME]

        class State_(ctypes.Structure):
            _fields_ = [("x", r * ns), ("h", r * 3), ("c", r * len(CONSTANTS)), ("c_dt", r),
                        ("iterations", ctypes.c_int),
                        ("resets", ctypes.c_ulong), ("samples", ctypes.c_ulong)]

        self.lib = ctypes.CDLL(lib or build(real))
        vec = ctypes.POINTER(r)
        for fn, args in (("epahrs_init", [ctypes.POINTER(State_), ctypes.POINTER(Config_), vec, vec]),
                         ("epahrs_init_attitude", [ctypes.POINTER(State_), ctypes.POINTER(Config_), vec, vec]),
                         ("epahrs_update", [ctypes.POINTER(State_), ctypes.POINTER(Config_), vec, vec, vec, r]),
                         ("epahrs_propagate", [ctypes.POINTER(State_), ctypes.POINTER(Config_), vec, r])):
            getattr(self.lib, fn).argtypes = args
            getattr(self.lib, fn).restype = ctypes.c_int
        arr, f64 = np.ctypeslib.ndpointer(self.dtype, flags="C_CONTIGUOUS"), np.ctypeslib.ndpointer(
            np.float64, flags="C_CONTIGUOUS")
        self.lib.epahrs_batch_update.argtypes = [ctypes.POINTER(State_), ctypes.POINTER(Config_), ctypes.c_long,
                                                 arr, arr, arr, arr, arr, arr, ctypes.POINTER(ctypes.c_long)]
        self.lib.epahrs_batch_update.restype = ctypes.c_int
        self.lib.epahrs_batch_log.argtypes = [ctypes.POINTER(State_), ctypes.POINTER(Config_), ctypes.c_long, f64,
                                              arr, arr, arr, ctypes.POINTER(ctypes.c_double), arr, arr,
                                              np.ctypeslib.ndpointer(np.int8, flags="C_CONTIGUOUS")]
        self.lib.epahrs_batch_log.restype = ctypes.c_long
        self.lib.epahrs_config_check.argtypes = [ctypes.POINTER(Config_)]
        self.lib.epahrs_config_check.restype = ctypes.c_int
        for fn in ("epahrs_get_quaternion", "epahrs_get_acceleration", "epahrs_get_bias", "epahrs_get_euler"):
            getattr(self.lib, fn).argtypes = [ctypes.POINTER(State_), vec]
            getattr(self.lib, fn).restype = None
        self.state = State_()
        self.c_config = Config_()
        for p in RUNTIME:
            value = p.number(getattr(config, p.name))
            setattr(self.c_config, p.name, int(value) if p.c_type == "int" else value)
        self.samples = 0


    def init(self, q=None, acc=None, mag=None, h=None):
        """TRIAD from ``acc``/``mag`` (``epahrs_init``), or ``q`` and ``h``
        (``epahrs_init_attitude``)."""
        if q is not None and h is not None:
            status = self.lib.epahrs_init_attitude(self.state, self.c_config, self._vec(q, 4), self._vec(h, 3))
        elif acc is not None and mag is not None:
            status = self.lib.epahrs_init(self.state, self.c_config, self._vec(acc, 3), self._vec(mag, 3))
        else:
            raise ValueError("init needs q and h, or an acc and mag sample")
        self._check(status, "epahrs_init")
        self.samples = 0
        return self

    def _get(self, fn, n):
        out = (self.c_real * n)()
        getattr(self.lib, fn)(self.state, out)
        return np.array(out[:], dtype=float)

    @property
    def estimate(self):
        return np.concatenate([self.quaternion, self.acceleration])

    @property
    def quaternion(self):
        return self._get("epahrs_get_quaternion", 4)

    @property
    def acceleration(self):
        return self._get("epahrs_get_acceleration", 3)

    @property
    def bias(self):
        return self._get("epahrs_get_bias", 3)

    @property
    def euler(self):
        return self._get("epahrs_get_euler", 3)

    @property
    def resets(self):
        """Gyro over-ranges seen, each a restart of the start-up schedule (``epahrs_get_resets``)."""
        return int(self.state.resets)

    @property
    def iterations(self):
        """Gauss-Newton steps of the last update (``epahrs_get_iterations``)."""
        return int(self.state.iterations)

    def config_check(self):
        """``epahrs_config_check`` of the config in use: 0 or a status code."""
        return int(self.lib.epahrs_config_check(self.c_config))

    @property
    def state_vector(self):
        return np.array(self.state.x[:], dtype=float)

    #: Samples per call of the batch entry points: the progress callback's step.
    BATCH_CHUNK = 100_000

    def _rows(self, name, value, n):
        arr = np.asarray(value, dtype=float)
        if arr.shape != (n, 3):
            raise ValueError(f"{name} must be an (N, 3) array with N = {n}, got {arr.shape}")
        return arr

    def _chunk(self, arr, start, end):
        """Rows ``start:end`` as the C wants them (contiguous, its precision): converted
        a chunk at a time, so a long log is not copied whole."""
        return np.ascontiguousarray(arr[start:end], dtype=self.dtype)

    def run(self, gyr, acc, mag, dt, progress=None):
        """N updates in C (``epahrs_batch_update``, in chunks of :data:`BATCH_CHUNK`),
        ``dt`` a scalar or N values: ``(q, a, bias)`` arrays of N rows, the same as N
        calls of :meth:`update`. A refused sample raises ``ValueError`` naming it; the
        state is then that after the samples before it."""
        n = len(gyr)
        gyr, acc, mag = (self._rows(k, v, n) for k, v in (("gyr", gyr), ("acc", acc), ("mag", mag)))
        dts = np.broadcast_to(np.asarray(dt, dtype=float), (n,))
        x, b = np.empty((n, 7), self.dtype), np.empty((n, 3), self.dtype)
        done = ctypes.c_long()
        for start in range(0, n, self.BATCH_CHUNK):
            end = min(n, start + self.BATCH_CHUNK)
            status = self.lib.epahrs_batch_update(self.state, self.c_config, end - start,
                                                  *(self._chunk(v, start, end) for v in (gyr, acc, mag, dts)),
                                                  x[start:end], b[start:end], ctypes.byref(done))
            self.samples += done.value
            self._check(status, f"sample {start + done.value}")
            if progress is not None:
                progress(end)
        x = x.astype(float, copy=False)
        return x[:, :4], x[:, 4:], b.astype(float, copy=False)

    def run_log(self, t, gyr, acc, mag, progress=None):
        """Samples 1… of a log through the rule of ``epahrs run`` in C
        (``epahrs_batch_log``: updated, else bridged by the gyro, else skipped; ``dt``
        from the times ``t``), the same as ``bench.batch_run`` sample by sample.
        Returns ``(x (N, 7), bias (N, 3), outcome (N,))``, row 0 the start; outcome 0
        updated, 1 bridged, 2 skipped."""
        n = len(t)
        t = np.ascontiguousarray(t, dtype=np.float64)
        gyr, acc, mag = (self._rows(k, v, n) for k, v in (("gyr", gyr), ("acc", acc), ("mag", mag)))
        x, b = np.empty((n, 7), self.dtype), np.empty((n, 3), self.dtype)
        outcome = np.zeros(n, np.int8)
        x[0], b[0] = self.estimate, self.bias
        t_last = ctypes.c_double(t[0])
        for start in range(1, n, self.BATCH_CHUNK):
            end = min(n, start + self.BATCH_CHUNK)
            self.lib.epahrs_batch_log(self.state, self.c_config, end - start, t[start:end],
                                      *(self._chunk(v, start, end) for v in (gyr, acc, mag)), ctypes.byref(t_last),
                                      x[start:end], b[start:end], outcome[start:end])
            if progress is not None:
                progress(end)
        self.samples += n - 1
        return x.astype(float, copy=False), b.astype(float, copy=False), outcome


class CTorqueEstimator:
    """The generated torque estimator (``epahrs_torque_*``) through ctypes."""

    def __init__(self, real="double", lib=None, order=None):
        from ..symbolic.torque import default_estimator

        self.order = order or default_estimator().order
        r = ctypes.c_double if real == "double" else ctypes.c_float
        self.c_real = r

        class State_(ctypes.Structure):
            _fields_ = [("s", r * self.order)]

        self.lib = ctypes.CDLL(lib or build(real))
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
