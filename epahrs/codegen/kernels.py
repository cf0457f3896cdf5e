"""The estimator's CasADi Functions as C source, in double and in float.

CasADi's ``CodeGenerator`` writes the kernels; textual passes make them fit the
project's C rules (``-std=c99 -Wall -Wextra -Werror -pedantic``, and for float no
double arithmetic). Unused parameters are marked ``(void)``. CasADi's tests for a
missing input (``arg[i]? arg[i][k] : 0``) and a missing output (``if (res[i]!=0)
...``) are dropped: the C API passes every input and output, and each test is a
compare and a branch at each of ~200 reads and ~250 writes, so a kernel called
directly (``src/epahrs_kernels_*.h``, not part of the API) needs every input and
output. CasADi's ``fmin``/``fmax`` helpers, which call libm's, become ternaries (one
comparison; the same result for numbers, and the estimator refuses NaN inputs). In
the float build every floating literal gets an ``f`` suffix and every libm call its
float twin (:data:`LIBM`: ``sqrt`` becomes ``sqrtf``, ``sin`` ``sinf``, ``atan2``
``atan2f``, ...), so that float C does float arithmetic only; ``fabs`` and
``copysign`` are sign-bit operations every compiler inlines (no libm call).
:func:`libm_functions` names what a kernel takes from libm, for its header.
"""

from __future__ import annotations

import os
import re
import tempfile

import casadi as ca

REALS = ("double", "float")
CODEGEN_OPTIONS = {"casadi_int": "int", "with_header": True}


_INPUT_READ = re.compile(r"\barg\[(\d+)\]\? arg\[\1\]\[(\d+)\] : 0")
_OUTPUT_WRITE = re.compile(r"\bif \(res\[(\d+)\]!=0\) (res\[\1\]\[\d+\]=)")
_DEFINITION = re.compile(r"^(?:[A-Za-z_][\w]*[\s\*]+)+(\w+)\(([^()]*)\)\s*\{$")
_MINMAX_BODY = re.compile(
    r"(casadi_real casadi_f(min|max)\(casadi_real x, casadi_real y\) \{\n)"
    r"/\* Pre-c99 compatibility \*/\n#if __STDC_VERSION__ < 199901L\n(  return x[<>]y \? x : y;\n)"
    r"#else\n  return f(?:min|max)\(x, y\);\n#endif\n")
#: The libm functions CasADi's C may call, each with a float twin ``NAMEf`` (C99).
LIBM = ("sqrt", "fabs", "copysign", "sin", "cos", "tan", "asin", "acos", "atan", "atan2", "sinh", "cosh", "tanh",
        "asinh", "acosh", "atanh", "exp", "expm1", "log", "log1p", "log10", "pow", "cbrt", "hypot", "erf", "erfc",
        "floor", "ceil", "fmod", "round", "trunc")
#: Of :data:`LIBM`, those every compiler inlines as sign-bit operations.
INLINED = ("fabs", "copysign")
_LIBM_CALL = re.compile(r"\b(" + "|".join(LIBM) + r")(f?)\(")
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


def _code_pieces(text):
    """``text`` split into code (even indices) and comments or strings (odd)."""
    return re.split(r'(/\*.*?\*/|"(?:\\.|[^"\\])*")', text, flags=re.S)


def _single_precision(text):
    """Float literals and the float twin of every libm call (:data:`LIBM`), outside
    comments and strings."""
    def fix(code):
        code = _FLOAT_LITERAL.sub(r"\1f", code)
        return _LIBM_CALL.sub(lambda m: f"{m.group(1)}f(", code)

    return "".join(p if i % 2 else fix(p) for i, p in enumerate(_code_pieces(text)))


def libm_functions(text):
    """The libm functions (double names, :data:`LIBM`) that the C ``text`` calls,
    sorted, without the inlined :data:`INLINED`."""
    names = {m.group(1) for i, p in enumerate(_code_pieces(text)) if not i % 2 for m in _LIBM_CALL.finditer(p)}
    return sorted(names - set(INLINED))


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
                text = _OUTPUT_WRITE.sub(r"\2", _INPUT_READ.sub(r"arg[\1][\2]", text))
                text = _MINMAX_BODY.sub(r"\1\3", text)
                if "fmin(" in text.replace("casadi_fmin(", "") or "fmax(" in text.replace("casadi_fmax(", ""):
                    raise RuntimeError("CasADi's fmin/fmax helpers changed: update kernels._MINMAX_BODY")
                text = _void_unused_parameters(text)
                if real == "float":
                    text = _single_precision(text)
            files[name + ext] = text
    return files


def work_sizes(header):
    """``{kernel: (sz_arg, sz_res, sz_iw, sz_w)}`` as the generated ``header`` declares
    them (``Function.sz_w()`` counts the SX temporaries the C keeps in locals)."""
    sizes = {}
    for name, what, value in re.findall(r"#define (\w+)_SZ_(ARG|RES|IW|W) (\d+)", header):
        sizes.setdefault(name, {})[what] = int(value)
    return {name: tuple(v[k] for k in ("ARG", "RES", "IW", "W")) for name, v in sizes.items()}
