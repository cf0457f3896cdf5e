"""``epahrs generate``: write ``generated_c/`` (kernels, C API, build files, examples).

Everything in ``generated_c/`` is written here, from the CasADi Functions, the
presets and the templates beside this module; a test regenerates it into a
temporary folder and compares, so the committed folder is always what the Python
produces.
"""

from __future__ import annotations

import math
import os
import re
import shutil
import string
import tempfile

from ..config import PRESETS, spline_n
from ..checks import MAX_TURN
from ..parameters import FIELD_NAMES, RUNTIME, VECTOR_INDEX
from ..symbolic.dynamics import CONSTANTS, NP, state_layout
from ..symbolic.problem import FIRST_STEP_PRIOR2, NK, NW, NX
from ..symbolic.torque import default_estimator, step_function
from .kernels import c_sources, kernel_sources, work_sizes

TEMPLATES = os.path.join(os.path.dirname(__file__), "templates")
#: Static files copied as they are: (template, destination in generated_c/).
STATIC = (
    ("epahrs_harness.c", "harness/epahrs_harness.c"),
    ("epahrs_longrun.c", "harness/epahrs_longrun.c"),
    ("Makefile", "Makefile"),
    ("CMakeLists.txt", "CMakeLists.txt"),
    ("README.md", "README.md"),
)


def _literal(value):
    """A C literal of a float: ``INFINITY`` for an infinite one."""
    value = float(value)
    return ("INFINITY" if value > 0 else "-INFINITY") if math.isinf(value) else repr(value)


def enum_constant(param, choice):
    """The C name of an enum parameter's choice: ``EPAHRS_FRAME_ENU``,
    ``EPAHRS_PREDICTION_GYRO_SPLINE``."""
    return f"EPAHRS_{param.name}_{re.sub(r'[^A-Za-z0-9]', '_', choice)}".upper()


def c_value(param, value):
    if param.kind == "enum":
        return enum_constant(param, value)
    if param.kind in ("flag", "count"):
        return str(int(value))
    return _literal(value)


def _c_doc(param):
    unit = f"{param.unit}, " if param.unit else ""
    if param.kind == "enum":
        return f"{param.doc}: " + " | ".join(enum_constant(param, c) for c in param.choices)
    return f"{unit}{param.doc}"


def config_declarations(params=RUNTIME):
    """The header's enum constants and the config struct's fields, from ``params``
    (``parameters.RUNTIME``, or a model's)."""
    enums = []
    for p in params:
        if p.kind == "enum":
            names = ", ".join(f"{enum_constant(p, c)} = {i}" for i, c in enumerate(p.choices))
            enums.append(f"enum {{ {names} }}; /* epahrs_config.{p.name} */")
    fields = "\n".join(f"    {p.c_type} {p.name}; /* {_c_doc(p)} */" for p in params)
    return "\n".join(enums), fields


def config_checks(params=RUNTIME):
    """The rows of ``epahrs_config_check``'s range tables: ``(real rows, int rows)``."""
    reals, ints = [], []
    for p in params:
        if p.c_type == "int":
            ints.append(f"    {{offsetof(epahrs_config, {p.name}), {int(p.lo)}, {int(p.hi)}}},")
        else:
            reals.append(f"    {{offsetof(epahrs_config, {p.name}), R({_literal(p.lo)}), R({_literal(p.hi)}), "
                         f"{int(p.lo_open)}, {int(p.hi_open)}}},")
    return "\n".join(reals), "\n".join(ints)


def api_sources(n, kernel_header):
    """``epahrs.h``, ``epahrs.c`` and the fuzz target from the templates, with the
    config struct, its checks and the presets from ``parameters.PARAMETERS`` and the
    work sizes ``kernel_header`` declares."""
    layout, state_size = state_layout(n)
    sizes = work_sizes(kernel_header)
    largest = [max(size[i] for size in sizes.values()) for i in range(4)]
    if largest[2] or largest[3]:
        raise ValueError(f"a kernel needs work arrays (iw {largest[2]}, w {largest[3]}): epahrs.c.in passes none")

    def values(name):
        cfg = PRESETS[name]
        return "\n".join(f"    c->{p.name} = {c_value(p, getattr(cfg, p.name))};" for p in RUNTIME)

    enums, fields = config_declarations()
    pack = [f"    p[{VECTOR_INDEX[p.name]}] = (epahrs_real)c->{p.name};" for p in RUNTIME]
    pack += [f"    p[{VECTOR_INDEX[k]}] = h[{i}];" for i, k in enumerate(FIELD_NAMES)]
    real_ranges, int_ranges = config_checks()
    fuzz_fields = "\n".join(f"    {{offsetof(epahrs_config, {p.name}), {int(p.c_type == 'int')}}},"
                             for p in RUNTIME)
    presets = "\n".join(f"void epahrs_config_{name}(epahrs_config *config);" for name in PRESETS)
    definitions = "\n\n".join(f"void epahrs_config_{name}(epahrs_config *c) {{\n{values(name)}\n}}" for name in PRESETS)
    subst = dict(
        spline_n=n, state_size=state_size, hist_size=layout["hist"].stop, config_enums=enums,
        config_fields=fields, n_params=NP, n_w=NW, nx=NX, preset_declarations=presets,
        preset_definitions=definitions, preset_names=", ".join(f"epahrs.preset(\"{name}\")" for name in PRESETS),
        bias_at=layout["bias"].start, acc_n_at=layout["acc_n"].start,
        kernel_arg=largest[0], kernel_res=largest[1],
        n_k=NK, n_const=len(CONSTANTS), fuzz_fields=fuzz_fields,
        preset_switch=fuzz_preset_switch(["default", "paper", "scenarios"]),
        state_finite=fuzz_state_finite([("x", "EPAHRS_STATE_SIZE")]),
        pack_values="\n".join(pack), real_ranges=real_ranges, int_ranges=int_ranges,
        inv_first_step_prior2=repr(1 / FIRST_STEP_PRIOR2), max_turn=repr(MAX_TURN), max_turn2=repr(MAX_TURN**2),
    )
    subst.update(c_parts(subst))
    return _render((("epahrs.h.in", "include/epahrs.h"), ("epahrs.c.in", "src/epahrs.c"),
                    ("epahrs_fuzz.c.in", "harness/epahrs_fuzz.c")), subst)


#: The C both libraries share (the built-in's and a toolkit model's), substituted into
#: their templates as ``$NAME_code``: the config's range check, the bit-level checks.
C_PARTS = ("config_check", "real_bits", "nonzero")


def c_parts(subst):
    """``{NAME_code: text}`` of :data:`C_PARTS`, filled with ``subst``."""
    out = {}
    for name in C_PARTS:
        with open(os.path.join(TEMPLATES, f"{name}.c.part")) as fh:
            out[f"{name}_code"] = string.Template(fh.read()).substitute(subst).rstrip("\n")
    return out


def _render(pairs, subst):
    """``{destination: text}`` of ``(template, destination)`` pairs filled with ``subst``."""
    out = {}
    for template, dest in pairs:
        with open(os.path.join(TEMPLATES, template)) as fh:
            out[dest] = string.Template(fh.read()).substitute(subst)
    return out


def torque_sources():
    """The torque estimator (eq. 23) of the default column model: kernels and API."""
    est = default_estimator()
    step = step_function(est)
    files = {}
    for real in ("double", "float"):
        files.update({f"src/{k}": v for k, v in c_sources(f"epahrs_torque_kernels_{real}", [step], real).items()})
    subst = dict(order=est.order, ts=repr(est.ts), m=est.m, p=repr(est.p), lag=repr(est.lag_s()),
                 sz_arg=step.sz_arg(), sz_res=step.sz_res(), sz_iw=step.sz_iw(), sz_w=step.sz_w())
    files.update(_render((("epahrs_torque.h.in", "include/epahrs_torque.h"),
                          ("epahrs_torque.c.in", "src/epahrs_torque.c")), subst))
    return files


def sources(step="closed_form"):
    """``{path in generated_c/: text}`` of every generated file; ``step``: the solver's
    step (``toolkit.builtin.STEPS``; the closed form is what ``generated_c/`` holds)."""
    n = spline_n()
    files = {}
    for real in ("double", "float"):
        files.update({f"src/{k}": v for k, v in kernel_sources(n, real, step).items()})
    files.update(api_sources(n, files["src/epahrs_kernels_double.h"]))
    files.update(torque_sources())
    for template, dest in STATIC:
        with open(os.path.join(TEMPLATES, template)) as fh:
            files[dest] = fh.read()
    from .cortex_m import example_sources  # the embedded sample sequence needs the estimator

    files.update(example_sources())
    return files


MARKER = "# generated_c"


def generate(out_dir, step="closed_form"):
    """Write ``generated_c/`` into ``out_dir`` (replaced whole; ``step`` as in
    :func:`sources`); returns the paths.

    An existing ``out_dir`` is replaced only if it is empty or was written here
    (its README.md starts with the marker line), so no user folder is wiped.
    """
    files = sources(step)
    write_tree(out_dir, files)
    return sorted(files)


#: The prefix of the built-in library's C names; a toolkit model's are its name.
PREFIX = "epahrs"


def fuzz_preset_switch(names):
    """The fuzz harness's choice of a config among the presets ``names``
    (``epahrs_config_<name>``), by one input byte."""
    lines = [f"    switch (take_byte(&b) % {len(names)}) {{"]
    for i, name in enumerate(names):
        label = "default" if i == len(names) - 1 else f"case {i}"
        lines.append(f"    {label}: epahrs_config_{name}(&c); break;")
    return "\n".join(lines + ["    }"])


def fuzz_state_finite(arrays):
    """The fuzz harness's check that the state's ``(field, size)`` arrays are finite."""
    return "\n".join(f"    for (i = 0; i < {size}; ++i) {{\n        if (!isfinite(s->{field}[i])) "
                      f"report(\"non-finite state\");\n    }}" for field, size in arrays)


def c_prefixed(text, prefix):
    """``text`` (C, a Makefile, a README) with the names of the C API carrying
    ``prefix`` in place of :data:`PREFIX`: for ``prefix = "my_model"``, ``epahrs_update``
    → ``my_model_update``, ``EPAHRS_OK`` (and ``-DEPAHRS_FLOAT``) → ``MY_MODEL_OK``,
    ``epahrs.h``/``epahrs.c`` → ``my_model.h``/``.c``, ``libepahrs_`` → ``libmy_model_``;
    so that two generated libraries link into one program."""
    if prefix == PREFIX:
        return text
    text = re.sub(rf"\b{PREFIX}_", f"{prefix}_", text)
    text = re.sub(rf"(?:\b|(?<=-D)){PREFIX.upper()}_", f"{prefix.upper()}_", text)  # -DEPAHRS_FLOAT too
    text = re.sub(rf"\blib{PREFIX}_", f"lib{prefix}_", text)
    return re.sub(rf"\b{PREFIX}\.([ch])\b", rf"{prefix}.\1", text)


def api_prefix(gen):
    """The prefix of the C names of the library generated into ``gen``: the name of its
    API header (``include/PREFIX.h``; the built-in's also has ``epahrs_torque.h``)."""
    if os.path.isfile(os.path.join(gen, "include", f"{PREFIX}.h")):
        return PREFIX
    found = [f[:-2] for f in os.listdir(os.path.join(gen, "include")) if f.endswith(".h")]
    if len(found) != 1:
        raise ValueError(f"{gen}/include: expected one API header, found {sorted(found)}")
    return found[0]


def write_tree(out_dir, files):
    """Write ``{path: text}`` into ``out_dir``, replaced whole, only if it is empty or
    was written here (its README.md starts with :data:`MARKER`): no user folder is
    wiped, and a failed write leaves the old folder as it was."""
    if os.path.isdir(out_dir) and os.listdir(out_dir):
        readme = os.path.join(out_dir, "README.md")
        head = open(readme).readline().rstrip() if os.path.isfile(readme) else ""
        if head != MARKER:
            raise ValueError(f"refusing to replace {out_dir}: not a folder written by epahrs generate")
    elif os.path.exists(out_dir) and not os.path.isdir(out_dir):
        raise ValueError(f"{out_dir} exists and is not a folder")
    # Written into a fresh sibling folder, then swapped in: a failed write leaves the
    # old folder as it was.
    parent = os.path.dirname(os.path.abspath(out_dir))
    os.makedirs(parent, exist_ok=True)
    tmp = tempfile.mkdtemp(prefix=".epahrs_generate_", dir=parent)
    try:
        for rel, text in sorted(files.items()):
            path = os.path.join(tmp, rel)
            os.makedirs(os.path.dirname(path), exist_ok=True)
            with open(path, "w") as fh:
                fh.write(text)
        if os.path.isdir(out_dir):
            old = tempfile.mkdtemp(prefix=".epahrs_old_", dir=parent)
            os.replace(out_dir, os.path.join(old, "generated"))
            os.replace(tmp, out_dir)
            shutil.rmtree(old)
        else:
            os.replace(tmp, out_dir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
