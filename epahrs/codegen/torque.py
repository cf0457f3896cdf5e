"""The torque estimator's C library (eq. 23, ``generated_torque/``): its kernels in
double and float and its API, from the templates beside this module."""

from __future__ import annotations

import os
import string

from ..symbolic.torque import default_estimator, step_function
from .text import write_tree
from .kernels import c_sources

TEMPLATES = os.path.join(os.path.dirname(__file__), "templates")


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
    with open(os.path.join(TEMPLATES, "README.md")) as fh:
        files["README.md"] = fh.read()
    return files


def generate_torque(out_dir):
    """Write the torque estimator's library into ``out_dir`` (as
    :func:`~epahrs.codegen.text.write_tree`); returns the paths."""
    files = torque_sources()
    write_tree(out_dir, files)
    return sorted(files)
