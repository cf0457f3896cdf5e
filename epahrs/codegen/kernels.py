"""The estimator's CasADi Functions as C source, in double and in float.

CasADi's ``CodeGenerator`` writes the kernels; two textual passes make them fit the
project's C rules (``-std=c99 -Wall -Wextra -Werror -pedantic``, and for float no
double arithmetic): unused parameters are marked ``(void)``, and in the float build
every floating literal gets an ``f`` suffix and ``sqrt`` becomes ``sqrtf``.
"""

from __future__ import annotations

import os
import re
import tempfile

import casadi as ca

from ..estimator import NEWTON_ITERATIONS
from ..symbolic.dynamics import (euler_function, init_attitude_function, init_function,
                                 propagate_function, update_function)

REALS = ("double", "float")
CODEGEN_OPTIONS = {"casadi_int": "int", "with_header": True}


def kernel_functions(n, iterations=NEWTON_ITERATIONS):
    """The Functions exported to C, in order."""
    return [update_function(n, iterations), init_function(n), init_attitude_function(n), euler_function(),
            propagate_function(n)]


_DEFINITION = re.compile(r"^(?:[A-Za-z_][\w]*[\s\*]+)+(\w+)\(([^()]*)\)\s*\{$")
_FLOAT_LITERAL = re.compile(r"(?<![\w.])(\d+\.\d*(?:[eE][+-]?\d+)?|\d+[eE][+-]?\d+)(?![\w.])")


def _void_unused_parameters(text):
    """After each function definition, ``(void)name;`` for every parameter."""
    out = []
    for line in text.splitlines():
        out.append(line)
        m = _DEFINITION.match(line)
        if m and m.group(2).strip() not in ("", "void"):
            names = [re.findall(r"\w+", piece)[-1] for piece in m.group(2).split(",")]
            out.append("  " + " ".join(f"(void){name};" for name in names))
    return "\n".join(out) + "\n"


def _single_precision(text):
    """Float literals and ``sqrtf``, outside comments and strings."""
    def fix(code):
        code = _FLOAT_LITERAL.sub(r"\1f", code)
        return re.sub(r"\bsqrt\(", "sqrtf(", code)

    pieces = re.split(r'(/\*.*?\*/|"(?:\\.|[^"\\])*")', text, flags=re.S)
    return "".join(p if i % 2 else fix(p) for i, p in enumerate(pieces))


def c_sources(name, functions, real):
    """``{filename: text}`` of the ``.c`` and ``.h`` CasADi writes for ``functions``,
    post-processed for the project's C rules."""
    if real not in REALS:
        raise ValueError(f"real must be one of {REALS}, got {real!r}")
    cg = ca.CodeGenerator(name, {**CODEGEN_OPTIONS, "casadi_real": real})
    for f in functions:
        cg.add(f)
    with tempfile.TemporaryDirectory() as tmp:
        cg.generate(tmp + os.sep)
        files = {}
        for ext in (".c", ".h"):
            with open(os.path.join(tmp, name + ext)) as fh:
                text = fh.read()
            if ext == ".c":
                text = _void_unused_parameters(text)
                if real == "float":
                    text = _single_precision(text)
            files[name + ext] = text
    return files


def kernel_sources(n, real):
    """The attitude estimator's kernels for ``real``."""
    return c_sources(f"epahrs_kernels_{real}", kernel_functions(n), real)


def work_sizes(n):
    """``{function name: (sz_arg, sz_res, sz_iw, sz_w)}`` of the kernels."""
    return {f.name(): (f.sz_arg(), f.sz_res(), f.sz_iw(), f.sz_w()) for f in kernel_functions(n)}
