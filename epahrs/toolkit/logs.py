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
    """The model on ``log`` by the rule of ``epahrs run``: started by ``init`` on
    sample 0, then each sample updated; if that is refused, bridged by the gyro
    (``propagate``); if that is refused too, skipped (the estimate carried forward, the
    next ``dt`` from the last accepted sample). The C engine runs the rule in C
    (``CModel.run_log``), the Python one sample by sample. Returns ``(x (N, nx),
    bridged indices, skipped indices)``."""
    params = {"frame": log.frame, **(params or {})}
    est = make_model_estimator(model, engine, real, params)
    est.init(acc=log.acc[0], mag=log.mag[0])
    if hasattr(est, "run_log"):
        x, _, outcome = est.run_log(log.t, log.gyr, log.acc, log.mag, progress)
        return x, np.flatnonzero(outcome == 1).tolist(), np.flatnonzero(outcome == 2).tolist()
    n = len(log.t)
    x = np.empty((n, model.nx))
    x[0] = est.estimate
    bridged, skipped, last = [], [], 0
    for k in range(1, n):
        dt = log.t[k] - log.t[last]
        try:
            x[k] = est.update(log.gyr[k], log.acc[k], log.mag[k], dt)
            last = k
        except ValueError:
            try:
                x[k] = est.propagate(log.gyr[k], dt)
                bridged.append(k)
                last = k
            except ValueError:
                x[k] = x[k - 1]
                skipped.append(k)
        if progress is not None and k % 5000 == 0:
            progress(k)
    return x, bridged, skipped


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


def report(model, log, x, bridged, skipped, params=None):
    """One line on the bad samples of a run: how many were bridged by the gyro and
    skipped, and why the first was refused."""
    if not bridged and not skipped:
        return "no bad sample"
    parts = [f"{len(idx)} {what}" for idx, what in ((bridged, "bridged by the gyro"),
                                                   (skipped, "refused and skipped")) if idx]
    first = min((bridged or [len(log)])[0], (skipped or [len(log)])[0])
    return f"{'; '.join(parts)}; the first, {refusal(model, log, x, first, params)}"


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
