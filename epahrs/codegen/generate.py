"""``epahrs generate``: write ``generated_c/`` (kernels, C API, build files, examples).

Everything in ``generated_c/`` is written here, from the CasADi Functions, the
presets and the templates beside this module; a test regenerates it into a
temporary folder and compares, so the committed folder is always what the Python
produces.
"""

from __future__ import annotations

import os
import shutil
import string
import tempfile

from ..config import PARAM_DOCS, PARAM_INDEX, PARAM_NAMES, PARAM_RANGES, PRESETS
from ..symbolic.dynamics import CONSTANTS, SCHEDULED, state_layout
from ..estimator import MAX_TURN
from ..symbolic.problem import FIRST_STEP_PRIOR2, NK, NX
from ..symbolic.torque import default_estimator, step_function
from .kernels import c_sources, kernel_sources, work_sizes

TEMPLATES = os.path.join(os.path.dirname(__file__), "templates")
H_NAMES = ("h_x", "h_y", "h_z")
CONFIG_NAMES = tuple(n for n in PARAM_NAMES if n not in H_NAMES)
#: Static files copied as they are: (template, destination in generated_c/).
STATIC = (
    ("epahrs_harness.c", "harness/epahrs_harness.c"),
    ("epahrs_fuzz.c", "harness/epahrs_fuzz.c"),
    ("epahrs_longrun.c", "harness/epahrs_longrun.c"),
    ("Makefile", "Makefile"),
    ("CMakeLists.txt", "CMakeLists.txt"),
    ("README.md", "README.md"),
)


def spline_n():
    sizes = {cfg.spline_n for cfg in PRESETS.values()}
    if len(sizes) != 1:
        raise ValueError(f"the presets must share one spline length for the C build, got {sizes}")
    return sizes.pop()


def _literal(value):
    return repr(float(value)) if abs(value) < 1e300 else repr(float(1e30 if value > 0 else -1e30))


def api_sources(n, kernel_header):
    """``epahrs.h`` and ``epahrs.c`` from the templates, with the presets' values and
    the work sizes ``kernel_header`` declares."""
    layout, state_size = state_layout(n)
    sizes = work_sizes(kernel_header)
    largest = [max(size[i] for size in sizes.values()) for i in range(4)]
    if largest[2] or largest[3]:
        raise ValueError(f"a kernel needs work arrays (iw {largest[2]}, w {largest[3]}): epahrs.c.in passes none")
    if len(SCHEDULED) > NX:
        raise ValueError(f"epahrs.c.in writes the {len(SCHEDULED)} scheduled parameters into x_next[{NX}]")
    dummy_h = (1.0, 0.0, 0.0)

    def values(name):
        p = PRESETS[name].params(dummy_h)
        return "\n".join(f"    c->{k} = {_literal(p[PARAM_INDEX[k]])};" for k in CONFIG_NAMES)

    fields = "\n".join(
        f"    epahrs_real {k};" + (f" /* {PARAM_DOCS[k]} */" if PARAM_DOCS[k] else "") for k in CONFIG_NAMES
    )
    pack = [f"    p[{PARAM_INDEX[k]}] = c->{k};" for k in CONFIG_NAMES]
    pack += [f"    p[{PARAM_INDEX[k]}] = h[{i}];" for i, k in enumerate(H_NAMES)]
    ranges = []
    for k in CONFIG_NAMES:
        lo, hi, lo_open, hi_open = PARAM_RANGES[k]
        ranges.append(f"    {{offsetof(epahrs_config, {k}), R({_literal(lo)}), R({_literal(hi)}), "
                      f"{int(lo_open)}, {int(hi_open)}}},")
    subst = dict(
        spline_n=n, state_size=state_size, hist_size=layout["hist"].stop, config_fields=fields,
        n_params=len(PARAM_NAMES),
        bias_at=layout["bias"].start, acc_n_at=layout["acc_n"].start,
        kernel_arg=largest[0], kernel_res=largest[1],
        n_k=NK, n_const=len(CONSTANTS),
        pack_values="\n".join(pack), range_values="\n".join(ranges), inv_first_step_prior2=repr(1 / FIRST_STEP_PRIOR2), max_turn=repr(MAX_TURN), max_turn2=repr(MAX_TURN**2), **{f"{name}_values": values(name) for name in PRESETS},
    )
    return _render((("epahrs.h.in", "include/epahrs.h"), ("epahrs.c.in", "src/epahrs.c")), subst)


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


def sources():
    """``{path in generated_c/: text}`` of every generated file."""
    n = spline_n()
    files = {}
    for real in ("double", "float"):
        files.update({f"src/{k}": v for k, v in kernel_sources(n, real).items()})
    files.update(api_sources(n, files["src/epahrs_kernels_double.h"]))
    files.update(torque_sources())
    for template, dest in STATIC:
        with open(os.path.join(TEMPLATES, template)) as fh:
            files[dest] = fh.read()
    from .cortex_m import example_sources  # the embedded sample sequence needs the estimator

    files.update(example_sources())
    return files


MARKER = "# generated_c"


def generate(out_dir):
    """Write ``generated_c/`` into ``out_dir`` (replaced whole); returns the paths.

    An existing ``out_dir`` is replaced only if it is empty or was written here
    (its README.md starts with the marker line), so no user folder is wiped.
    """
    if os.path.isdir(out_dir) and os.listdir(out_dir):
        readme = os.path.join(out_dir, "README.md")
        head = open(readme).readline().rstrip() if os.path.isfile(readme) else ""
        if head != MARKER:
            raise ValueError(f"refusing to replace {out_dir}: not a folder written by epahrs generate")
    elif os.path.exists(out_dir) and not os.path.isdir(out_dir):
        raise ValueError(f"{out_dir} exists and is not a folder")
    files = sources()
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
    return sorted(files)
