"""A model on a recorded log (``epahrs run --model``, ``epahrs bench --model``)."""

from __future__ import annotations

import numpy as np

from ..checks import reading
from .estimator import ModelEstimator, run_rule, smooth_started
from .clib import CModel


def make_estimator(model, engine="c", real="double", params=None, lib=None):
    """``c``: the model's generated C (``real``; ``lib`` a library built from it, else
    built from the cache's); ``python``: its Gauss-Newton solver in Python; ``ipopt``:
    its reference."""
    if engine == "c":
        return CModel(model, real, params, lib)
    if engine in ("python", "ipopt"):
        return ModelEstimator(model, "embedded" if engine == "python" else "ipopt", params)
    raise ValueError(f"engine must be c, python or ipopt, got {engine!r}")


def run_started(est, t, gyr, acc, mag, progress=None, signals=()):
    """Samples 1… of a stream through a started estimator, by the rule of ``epahrs
    run``: each sample updated (a magnetometer row of three NaN: without one); if that
    is refused, bridged by the gyro
    (``propagate``); if that is refused too, skipped (the estimate carried forward, the
    next ``dt`` from the last accepted sample). The C engine runs the rule in C
    (``CModel.run_log``), the Python ones sample by sample. Returns ``(x (N, nx),
    {name: (N, size)} of the signals and outputs named in ``signals``, outcome (N,))``:
    0 updated, 1 bridged, 2 skipped; row 0 the start. The outputs are computed from
    ``x`` after the run."""
    outputs = [name for name in signals if name in {out.name for out in est.model.outputs}] if signals else []
    x, kept, outcome = run_rule(est, t, gyr, acc, mag, progress, [n for n in signals if n not in outputs])
    if outputs:
        kept.update(est.output_rows(x, outputs))
    return x, kept, outcome


def startable(gyr, acc, mag):
    """(N,) bool: the samples a run may start on: a finite gyro, a finite, non-zero
    accelerometer reading, and a magnetometer reading that is finite and non-zero, or
    none (a row of three NaN) where no row of ``mag`` has one: a log with a
    magnetometer starts where it has a reading, so that the start has a heading (a
    slower magnetometer's first reading may come some samples in). Rows of (N, 3)
    arrays."""
    def good(v):
        return np.all(np.isfinite(v), axis=1) & np.any(v != 0, axis=1)

    none = np.all(np.isnan(mag), axis=1)
    return good(acc) & np.all(np.isfinite(gyr), axis=1) & (good(mag) | (none & none.all()))


def start_on(est, acc, mag):
    """``est.init`` on one sample; ``False`` if the estimator refuses it."""
    try:
        est.init(acc=acc, mag=reading(mag))
        return True
    except ValueError:
        return False


def start_sample(est, log):
    """``est`` started (``init``) on the first sample of ``log`` it accepts
    (:func:`startable`, and a start the estimator does not refuse). Returns that
    sample's index; ``ValueError`` if there is none."""
    for k in np.flatnonzero(startable(log.gyr, log.acc, log.mag)):
        if start_on(est, log.acc[k], log.mag[k]):
            return int(k)
    raise ValueError(f"{log.name}: no sample to start on (a finite gyro, a finite non-zero accelerometer reading, "
                     "a finite non-zero magnetometer reading if the log has any, that the estimator accepts)")


def run_from_start(est, log, progress=None, signals=(), run=None):
    """``est`` started by :func:`start_sample` on ``log``, then ``run(est, t, gyr, acc,
    mag)`` (default :func:`run_started`) over the samples from there; the rows before it
    are the start's, skipped (outcome 2). Returns ``run``'s tuple, each array of the
    log's length."""
    k = start_sample(est, log)
    if run is None:
        out = run_started(est, log.t[k:], log.gyr[k:], log.acc[k:], log.mag[k:], progress, signals)
    else:
        out = run(est, log.t[k:], log.gyr[k:], log.acc[k:], log.mag[k:])
    if k == 0:
        return out

    def padded(rows, fill=None):
        return np.concatenate([np.repeat(rows[:1], k, axis=0) if fill is None else np.full(k, fill, rows.dtype), rows])

    x, kept, outcome, *rest = out
    return (padded(x), {name: padded(v) for name, v in kept.items()}, padded(outcome, 2),
            *(padded(v) for v in rest))


def run_stream(est, batches, emit, series=()):
    """A live stream through ``est`` by the rule of ``epahrs run``, each batch's
    estimates given to ``emit(t, x, {name: rows})`` as soon as the batch is in.
    ``batches`` yields ``(t, gyr, acc, mag)`` arrays of the samples that have arrived
    (``mag`` rows of three NaN: none). The run starts on the first sample it can start
    on (:func:`startable`, :func:`start_on`; the samples before it are not emitted);
    each later sample is updated, bridged or skipped as in a log (the estimator's
    ``run_rule``, in C for the C engine, from the last sample accepted). ``series``:
    the signals and outputs to emit. Returns the counts ``{before_start, updated,
    bridged, skipped}``."""
    outputs = {out.name for out in est.model.outputs}
    kept = [name for name in series if name not in outputs]
    counts = dict.fromkeys(("before_start", "updated", "bridged", "skipped"), 0)
    last = None  # the time of the last sample accepted
    for t, gyr, acc, mag in batches:
        if last is None:
            k = next((k for k in np.flatnonzero(startable(gyr, acc, mag)) if start_on(est, acc[k], mag[k])), None)
            counts["before_start"] += len(t) if k is None else int(k)
            if k is None:
                continue
            t, gyr, acc, mag = (v[k:] for v in (t, gyr, acc, mag))
            if len(t) > 1:  # row 0 the start
                x, rows, outcome = run_rule(est, t, gyr, acc, mag, signals=kept)
            else:
                x, rows, outcome = est.estimate[None], {n: est.signal(n)[None] for n in kept}, np.zeros(1, np.int8)
            counts["updated"] -= 1  # the start is not an update
        else:
            pad = (lambda v: np.vstack([v[:1], v]))
            x, rows, outcome = run_rule(est, np.r_[last, t], pad(gyr), pad(acc), pad(mag), signals=kept)
            x, outcome, rows = x[1:], outcome[1:], {name: v[1:] for name, v in rows.items()}
        accepted = np.flatnonzero(outcome < 2)
        if len(accepted):
            last = t[accepted[-1]]
        for code, key in enumerate(("updated", "bridged", "skipped")):
            counts[key] += int(np.sum(outcome == code))
        at = [name for name in series if name in outputs]
        if at:
            rows.update(est.output_rows(x, at))
        emit(t, x, rows)
    return counts


def run_log(model, log, engine="c", real="double", params=None, progress=None, signals=(), lib=None):
    """The model on ``log`` (:func:`make_estimator`, ``params`` over the log's frame),
    by :func:`run_from_start`. Returns its ``(x, signals, outcome)``."""
    est = make_estimator(model, engine, real, {"frame": log.frame, **(params or {})}, lib)
    return run_from_start(est, log, progress, signals)


def smooth_log(model, log, engine="c", real="double", params=None, progress=None, series=(), lib=None, tol=1e-9,
               max_iter=20, window=None):
    """The whole ``log`` smoothed by :func:`smooth_started` from the model's estimator
    (:func:`make_estimator`: ``engine``, ``real``, ``params`` over the log's frame,
    ``lib``) started by :func:`run_from_start`. Returns ``(x, signals, outcome,
    x_filter)``."""
    est = make_estimator(model, engine, real, {"frame": log.frame, **(params or {})}, lib)
    return run_from_start(est, log, run=lambda e, *sensors: smooth_started(e, *sensors, series, progress, tol,
                                                                             max_iter, window))


def refusal(model, log, x, k, params=None):
    """Why sample ``k`` of ``log`` was refused after the estimates ``x`` (of
    :func:`run_log`): the sample replayed in Python from ``x[k − 1]``, whose
    message names the field, or the term or block that gave no step; before the
    :func:`start_sample`, that it is the start's."""
    est = ModelEstimator(model, "embedded", {"frame": log.frame, **(params or {})})
    start = start_sample(est, log)
    if k < start:
        return f"sample {k}: before sample {start}, the first the run can start on (its estimate there)"
    est.init(x=x[k - 1], h=est.h)
    est.samples = k
    try:
        est.update(log.gyr[k], log.acc[k], reading(log.mag[k]), log.t[k] - log.t[k - 1])
    except ValueError as err:
        return str(err)
    return f"sample {k}: refused by the C, accepted by the Python run of the same solver"


def report(model, log, x, outcome, params=None):
    """One line on the bad samples of a run (``outcome`` of :func:`run_log`): how many
    were bridged by the gyro and skipped, and why the first was refused."""
    bridged, skipped = np.flatnonzero(outcome == 1), np.flatnonzero(outcome == 2)
    if not len(bridged) and not len(skipped):
        return "no bad sample"
    parts = [f"{len(idx)} {what}" for idx, what in ((bridged, "bridged by the gyro"),
                                                   (skipped, "refused and skipped")) if len(idx)]
    first = int(np.flatnonzero(outcome)[0])
    return f"{'; '.join(parts)}; the first, {refusal(model, log, x, first, params)}"
