"""A model on a recorded log (``epahrs run --model``, ``epahrs bench --model``)."""

from __future__ import annotations

import numpy as np

from ..outputs import atomic_open
from .estimator import ModelEstimator
from .loader import CModel


def make_model_estimator(model, engine="c", real="double", params=None):
    """``c``: the model's generated C (``real``); ``python``: its Gauss-Newton solver in
    Python; ``ipopt``: its reference."""
    if engine == "c":
        return CModel(model, real, params)
    if engine in ("python", "ipopt"):
        return ModelEstimator(model, "embedded" if engine == "python" else "ipopt", params)
    raise ValueError(f"engine must be c, python or ipopt, got {engine!r}")


def run_model_log(model, log, engine="c", real="double", params=None, progress=None):
    """The model on ``log``: started by ``init`` on sample 0, then one update per
    sample; a refused sample is skipped (the estimate carried forward, the next ``dt``
    from the last accepted one). The C engine runs the rule in C
    (``CModel.run_log``), the Python one sample by sample. Returns ``(x (N, nx),
    skipped indices)``."""
    params = {"frame": log.frame, **(params or {})}
    est = make_model_estimator(model, engine, real, params)
    est.init(acc=log.acc[0], mag=log.mag[0])
    if hasattr(est, "run_log"):
        x, skipped = est.run_log(log.t, log.gyr, log.acc, log.mag, progress)
        return x, np.flatnonzero(skipped).tolist()
    n = len(log.t)
    x = np.empty((n, model.nx))
    x[0] = est.estimate
    skipped, last = [], 0
    for k in range(1, n):
        try:
            x[k] = est.update(log.gyr[k], log.acc[k], log.mag[k], log.t[k] - log.t[last])
            last = k
        except ValueError:
            x[k] = x[k - 1]
            skipped.append(k)
        if progress is not None and k % 5000 == 0:
            progress(k)
    return x, skipped


def refusal(model, log, x, k, params=None):
    """Why sample ``k`` of ``log`` was refused after the estimates ``x`` (of
    :func:`run_model_log`): the sample replayed in Python from ``x[k − 1]``, whose
    message names the field, or the term or block that gave no step."""
    est = ModelEstimator(model, "embedded", {"frame": log.frame, **(params or {})})
    est.init(acc=log.acc[0], mag=log.mag[0])
    est.init(x=x[k - 1], h=est.h)
    est.samples = k
    try:
        est.update(log.gyr[k], log.acc[k], log.mag[k], log.t[k] - log.t[k - 1])
    except ValueError as err:
        return str(err)
    return f"sample {k}: refused by the C, accepted by the Python run of the same solver"


def report(model, log, x, skipped, params=None):
    """One line on the refused samples of a run: how many, and why the first was."""
    if not skipped:
        return "no bad sample"
    return f"{len(skipped)} samples refused and skipped; the first, {refusal(model, log, x, skipped[0], params)}"


def csv_header(model):
    """``t``, then each block's entries: ``qw,qx,qy,qz`` for the quaternion, ``NAME_i``
    for the others."""
    names = ["t"]
    for b in model.blocks:
        names += ["qw", "qx", "qy", "qz"] if b.kind == "quaternion" else [f"{b.name}_{i}" for i in range(b.size)]
    return names


def write_model_csv(path, model, t, x):
    """One row per sample (``%.10g``), written atomically."""
    with atomic_open(path) as fh:
        fh.write(",".join(csv_header(model)) + "\n")
        np.savetxt(fh, np.column_stack([t, x]), fmt="%.10g", delimiter=",")
