"""Build generated C with the system compiler and load it back into Python.

What every ctypes driver shares (:class:`CApi`, the compiler, the cache, a checkout's
folders), the torque estimator's library (``generated_torque/``) and driver
(:class:`CTorqueEstimator`), and :func:`external_kernel`,
a generated kernel loaded as a CasADi Function (``casadi.external``) to compare it
output by output with its source. A model's library (the built-in's ``generated_c/``
included) is driven by ``toolkit.loader.CModel``.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess

import casadi as ca
import numpy as np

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


def package_digest():
    """A hash of the package's own files: what the generated C is made from."""
    digest = hashlib.sha256()
    top = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    for folder, _, names in sorted(os.walk(top)):
        for name in sorted(names):
            if name.endswith((".py", ".in", ".c", ".h", ".ld", ".md")) or name in ("Makefile", "CMakeLists.txt"):
                with open(os.path.join(folder, name), "rb") as fh:
                    digest.update(name.encode() + fh.read())
    return digest.hexdigest()[:16]


def checkout_folder(name):
    """``name`` (``generated_c``, ``generated_torque``) beside the package in a
    checkout, or None."""
    here = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))), name)
    return here if os.path.isfile(os.path.join(here, "README.md")) else None


def torque_source_dir():
    """The committed ``generated_torque/`` next to the package in a checkout, else the
    one generated from the installed package into :func:`cache_dir` (once per version of
    the package's files)."""
    here = checkout_folder("generated_torque")
    if here:
        return here
    out = os.path.join(cache_dir(), f"generated_torque_{package_digest()}")
    if not os.path.isfile(os.path.join(out, "include", "epahrs_torque.h")):
        from .torque import generate_torque

        generate_torque(out)
    return out


def cached_source(stem, text):
    """``text`` written once into the cache's build folder as ``STEM_HASH.c`` (by its
    content's hash, atomically); returns the path."""
    folder = os.path.join(cache_dir(), "build")
    os.makedirs(folder, exist_ok=True)
    path = os.path.join(folder, f"{stem}_{hashlib.sha256(text.encode()).hexdigest()[:16]}.c")
    if not os.path.isfile(path):
        with open(path + f".{os.getpid()}.tmp", "w") as out:
            out.write(text)
        os.replace(path + f".{os.getpid()}.tmp", path)
    return path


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


def build_torque(real="double", source_dir=None, build_dir=None):
    """Compile the torque estimator (``generated_torque/``, double or float) into a
    shared library with the project's warning flags; returns its path (cached)."""
    if real not in ("double", "float"):
        raise ValueError(f"real must be 'double' or 'float', got {real!r}")
    src = source_dir or torque_source_dir()
    files = [os.path.join(src, "src", name) for name in ("epahrs_torque.c", f"epahrs_torque_kernels_{real}.c")]
    flags = WARNINGS + ["-O2", "-I" + os.path.join(src, "include"), "-I" + os.path.join(src, "src")]
    if real == "float":
        flags += ["-DEPAHRS_FLOAT", "-Wdouble-promotion"]
    return _compile(files, flags, f"epahrs_torque_{real}", build_dir,
                    headers=[os.path.join(src, "include", "epahrs_torque.h")])


def build_kernels_for_casadi(source_dir, build_dir=None):
    """The double kernels of the library in ``source_dir`` (``generated_c/``) alone, with
    ``casadi_int`` as CasADi's own ``long long``, so that ``casadi.external`` can load
    them (same arithmetic as the product build)."""
    return _compile([os.path.join(source_dir, "src", "epahrs_kernels_double.c")],
                    ["-O2", "-Dcasadi_int=long long"], "epahrs_kernels_casadi", build_dir)


def external_kernel(name, lib):
    """A generated double kernel as a CasADi Function (``lib`` from
    :func:`build_kernels_for_casadi`)."""
    return ca.external(name, lib)


class CApi:
    """What the ctypes drivers of a generated library share (``lib``, ``state``,
    ``c_config``, ``c_real`` and ``samples`` theirs): vectors in the build's precision,
    a status code as a ``ValueError`` naming it, ``PREFIX_update`` (``PREFIX_update_imu``),
    ``PREFIX_propagate``; ``prefix`` the library's C names' (``codegen.generate.c_prefixed``)."""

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
