"""What the C generators share: the C names of a library (:func:`c_prefixed`), the
config struct's declarations and range checks from a parameter table, the fuzz
harness's parts, and the folder writer (:func:`write_tree`). ``codegen.generate`` writes
a model's library (the built-in's ``generated_c/`` included), ``codegen.torque`` the
torque estimator's (``generated_torque/``); a test regenerates both folders and
compares, so what is committed is always what the Python produces.
"""

from __future__ import annotations

import math
import os
import re
import shutil
import tempfile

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


def config_declarations(params):
    """The header's enum constants and the config struct's fields, from ``params``
    (a model's parameters)."""
    enums = []
    for p in params:
        if p.kind == "enum":
            names = ", ".join(f"{enum_constant(p, c)} = {i}" for i, c in enumerate(p.choices))
            enums.append(f"enum {{ {names} }}; /* epahrs_config.{p.name} */")
    fields = "\n".join(f"    epahrs_real {p.name}; /* {_c_doc(p)} */" for p in params)
    return "\n".join(enums), fields


def config_checks(params):
    """The rows of ``epahrs_config_check``'s range tables: ``(real rows, whole-number
    rows)``."""
    reals, ints = [], []
    for p in params:
        if p.whole:
            ints.append(f"    {{offsetof(epahrs_config, {p.name}), {int(p.lo)}, {int(p.hi)}}},")
        else:
            reals.append(f"    {{offsetof(epahrs_config, {p.name}), R({_literal(p.lo)}), R({_literal(p.hi)}), "
                         f"{int(p.lo_open)}, {int(p.hi_open)}}},")
    return "\n".join(reals), "\n".join(ints)


#: The first lines of the READMEs of the folders ``epahrs generate`` writes.
MARKERS = ("# generated_c", "# generated_torque")

#: The prefix of the C names in the templates; a model's library's are its name.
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
    # A name that already carries the prefix (the model's own name, written into the
    # text before, such as its kernels' file) is left as it is: for a prefix that
    # starts with epahrs_ too.
    own = rf"(?!{re.escape(prefix[len(PREFIX) + 1:])}_)" if prefix.startswith(PREFIX + "_") else ""
    text = re.sub(rf"\b{PREFIX}_{own}", f"{prefix}_", text)
    text = re.sub(rf"(?:\b|(?<=-D)){PREFIX.upper()}_{own.upper()}", f"{prefix.upper()}_", text)  # -DEPAHRS_FLOAT too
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
    was written here (its README.md starts with one of :data:`MARKERS`): no user folder is
    wiped, and a failed write leaves the old folder as it was."""
    if os.path.isdir(out_dir) and os.listdir(out_dir):
        readme = os.path.join(out_dir, "README.md")
        head = open(readme).readline().rstrip() if os.path.isfile(readme) else ""
        if head not in MARKERS:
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
