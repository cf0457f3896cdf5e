"""``--model FILE.py:NAME``: a model from a Python file outside the package."""

from __future__ import annotations

import os
import runpy

from ..parameters import PARAMETERS
from .model import Model

#: What ``--param`` takes for a flag.
FLAG_WORDS = {"true": True, "1": True, "false": False, "0": False}


def load_model(spec):
    """The :class:`~epahrs.toolkit.Model` named ``NAME`` in the Python file ``FILE.py``
    (``spec = "FILE.py:NAME"``; ``NAME`` may also be a function that returns one),
    built (checked) before it is returned. ``ValueError`` naming what is wrong."""
    path, sep, name = spec.rpartition(":")
    if not sep or not path or not name:
        raise ValueError(f"--model takes FILE.py:NAME, got {spec!r}")
    if not os.path.isfile(path):
        raise ValueError(f"--model: no file {path!r}")
    namespace = runpy.run_path(path, run_name=f"epahrs_model_{os.path.splitext(os.path.basename(path))[0]}")
    if name not in namespace:
        models = sorted(k for k, v in namespace.items() if isinstance(v, Model))
        raise ValueError(f"--model: {path} defines no {name!r}" + (f" (its models: {', '.join(models)})" if models else ""))
    model = namespace[name]
    if callable(model) and not isinstance(model, Model):
        model = model()
    if not isinstance(model, Model):
        raise ValueError(f"--model: {path}:{name} is not an epahrs.toolkit.Model, got {type(model).__name__}")
    model.build()
    return model


def parse_params(model, text):
    """``--param NAME=VALUE,...`` as ``{name: value}`` for ``model``: a number, ``inf``,
    an enum's choice (``frame=NED``), a flag's ``true``/``false``; each checked against
    its range later, by the estimator. ``model=None``: the built-in model, whose
    parameters are the table's (``parameters.PARAMETERS``), set over its preset."""
    out = {}
    params = PARAMETERS if model is None else model.parameters
    owner = "the built-in model" if model is None else f"model {model.name!r}"
    by_name = {p.name: p for p in params}
    for item in filter(None, (p.strip() for p in (text or "").split(","))):
        name, sep, value = (s.strip() for s in item.partition("="))
        if not sep:
            raise ValueError(f"--param: expected NAME=VALUE, got {item!r}")
        if name not in by_name:
            raise ValueError(f"--param: {owner} has no parameter {name!r}; its parameters: {', '.join(by_name)}")
        par = by_name[name]
        if par.kind == "flag":
            if value.lower() not in FLAG_WORDS:
                raise ValueError(f"--param: {name} is a flag: give true or false, got {value!r}")
            out[name] = FLAG_WORDS[value.lower()]
            continue
        try:
            out[name] = value if par.kind == "enum" else int(value) if par.kind == "count" else float(value)
        except ValueError:
            raise ValueError(f"--param: {name} must be a number, got {value!r}") from None
    return out
