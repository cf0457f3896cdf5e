"""Generated C built into shared libraries with the system compiler.

The compiler and the warning flags of every build, the per-user cache (sources and
libraries named by their content's hash, so each is built once), a checkout's
committed folders (``generated_c/``, ``generated_torque/``), and the libraries: a
model's (its generated C and the batch entry ``batch.c``), the torque estimator's, and
the kernels alone for ``casadi.external``. ``engines.clib`` loads them.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess

from .generate import generate, sources
from .text import c_prefixed

WARNINGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic"]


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


def compile_library(files, flags, tag, build_dir, headers=()):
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
    return compile_library(files, flags, f"epahrs_torque_{real}", build_dir,
                    headers=[os.path.join(src, "include", "epahrs_torque.h")])


def build_kernels_for_casadi(source_dir, build_dir=None):
    """The double kernels of the library in ``source_dir`` (``generated_c/``) alone, with
    ``casadi_int`` as CasADi's own ``long long``, so that ``casadi.external`` can load
    them (same arithmetic as the product build)."""
    return compile_library([os.path.join(source_dir, "src", "epahrs_kernels_double.c")],
                    ["-O2", "-Dcasadi_int=long long"], "epahrs_kernels_casadi", build_dir)


def default_source_dir():
    """The built-in model's library: the committed ``generated_c/`` next to the package
    in a checkout, else the one generated from the installed package into the cache
    (once per version of the package's files)."""
    here = checkout_folder("generated_c")
    if here:
        return here
    out = os.path.join(cache_dir(), f"generated_c_{package_digest()}")
    if not os.path.isfile(os.path.join(out, "include", "epahrs.h")):
        from ..models.default import model  # the model and its generator, only when it runs

        generate(model, out)
    return out


def source_dir(model):
    """The model's C library (without the bare-metal example) generated into the
    cache, once per content."""
    files = sources(model, examples=False)
    digest = hashlib.sha256("".join(k + v for k, v in sorted(files.items())).encode()).hexdigest()[:16]
    out = os.path.join(cache_dir(), f"model_{model.name}_{digest}")
    if not os.path.isfile(os.path.join(out, "include", f"{model.name}.h")):
        generate(model, out, examples=False)
    return out


#: The batch entry point compiled beside a model's generated C (not part of it).
BATCH_SOURCE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "batch.c")


def build(model, real="double", src=None):
    """Compile the model's C library (``real``: double or float; ``src`` a folder it
    was generated into, else the cache's) and the batch entry point (``batch.c`` with
    the model's C names, written into the cache, never into ``src``) into a shared
    library with the project's warning flags; returns its path (cached)."""
    src = src or source_dir(model)
    name = model.name
    with open(BATCH_SOURCE) as fh:
        text = c_prefixed(fh.read(), name)
    batch = cached_source(f"{name}_batch", text)
    files = [os.path.join(src, "src", f"{name}.c"), os.path.join(src, "src", f"{name}_kernels_{real}.c"), batch]
    flags = WARNINGS + ["-O2", "-I" + os.path.join(src, "include"), "-I" + os.path.join(src, "src")]
    if real == "float":
        flags += [f"-D{name.upper()}_FLOAT", "-Wdouble-promotion"]
    return compile_library(files, flags, f"model_{name}_{real}", None, headers=[os.path.join(src, "include", f"{name}.h")])
