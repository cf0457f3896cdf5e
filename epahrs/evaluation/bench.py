"""``epahrs run`` and ``epahrs bench``: the estimators on recorded logs, scored with
the BROAD metric (RMSE over the movement samples, NaN reference samples dropped)."""

from __future__ import annotations

import time

import numpy as np

from ..config import preset
from ..outputs import atomic_open
from ..estimator import Estimator
from ..symbolic import initial
from . import data, metrics
from .data import group_of
from .methods import c_estimator, ekf_run
from .peers import PEERS, run_peer

OURS = ("epahrs", "epahrs-paper")
ESTIMATORS = OURS + ("mekf", "aekf") + PEERS
GROUPS = ("all", "undisturbed", "disturbed")
#: Noise settings of the EKFs on real data (per sample): gyro, accelerometer (with
#: room for motion), unit magnetometer, bias drive, bias decay rate.
EKF_REAL_NOISE = np.array([0.005, 0.5, 0.05, 1e-6, 0.0])


def config_for(name, log, changes=None):
    """``epahrs``: the default preset (tuned on real data) with ``changes``
    (``{field: value}``); ``epahrs-paper``: the paper's method."""
    if name == "epahrs":
        return preset("default", **{"frame": log.frame, **(changes or {})})
    return preset("paper", frame=log.frame)


class RunReport:
    """Bad samples of a batch run, with their first indices: ``bridged`` by the gyro
    (accelerometer or magnetometer unusable), ``skipped`` (the gyro or dt unusable too:
    estimate carried forward)."""

    def __init__(self):
        self.bridged, self.skipped = [], []

    def __str__(self):
        if not self.bridged and not self.skipped:
            return "no bad sample"

        def part(idx, what):
            return f"{len(idx)} {what} (first: {', '.join(str(i) for i in idx[:5])})" if idx else ""

        return "bad samples: " + "; ".join(p for p in (part(self.bridged, "bridged by the gyro"),
                                                      part(self.skipped, "skipped, estimate carried forward")) if p)


def make_estimator(config, engine="c", real="double", lib=None):
    """The project's estimator: ``c`` the generated C of the built-in model
    (``generated_c/``, ``real``; ``lib`` a library built from it), ``python`` the
    embedded solver in Python, ``ipopt`` the reference."""
    if engine == "c":
        return c_estimator(config, real, lib)
    if engine in ("python", "ipopt"):
        return Estimator(config, solver="embedded" if engine == "python" else "ipopt")
    raise ValueError(f"engine must be c, python or ipopt, got {engine!r}")


def run_ours(log, config, engine="c", real="double", progress=None):
    """The project's estimator (:func:`make_estimator`) on a log: TRIAD start on
    sample 0, then :func:`batch_run`. Returns ``(x (N, 7), bias (N, 3), report)``."""
    est = make_estimator(config, engine, real)
    est.init(acc=log.acc[0], mag=log.mag[0])
    return batch_run(est, log.t, log.gyr, log.acc, log.mag, progress)


def batch_run(est, t, gyr, acc, mag, progress=None):
    """A started estimator over samples 1… of a stream, by the rule of ``epahrs run``:
    a sample with an unusable accelerometer or magnetometer is bridged by the gyro
    (``propagate``), one with an unusable gyro or time step is skipped (estimate carried
    forward, and the next accepted sample gets the time since the last accepted one);
    both are counted in the report. Returns ``(x (N, 7), bias (N, 3), report)``, row 0
    the start. The C engine runs the same rule in C (``CModel.run_log``), the
    Python one :func:`batch_run_per_sample`."""
    if not hasattr(est, "run_log"):
        return batch_run_per_sample(est, t, gyr, acc, mag, progress)
    x, signals, outcome = est.run_log(t, gyr, acc, mag, progress, signals=("bias",))
    b = signals["bias"]
    report = RunReport()
    report.bridged, report.skipped = np.flatnonzero(outcome == 1).tolist(), np.flatnonzero(outcome == 2).tolist()
    return x, b, report


def _bias(est):
    """The gyro bias of the built-in estimator: a model's signal, or the Python
    estimator's property."""
    return est.signal("bias") if hasattr(est, "signal") else est.bias


def batch_run_per_sample(est, t, gyr, acc, mag, progress=None):
    """:func:`batch_run`'s rule, one ``update`` (or ``propagate``) call per sample."""
    report = RunReport()
    n = len(t)
    x, b = np.empty((n, 7)), np.empty((n, 3))
    x[0], b[0] = est.estimate, _bias(est)
    last = 0  # the last sample accepted: dt is the time since it
    for k in range(1, n):
        dt = t[k] - t[last]
        try:
            x[k] = est.update(gyr[k], acc[k], mag[k], dt)
            last = k
        except ValueError:
            try:
                x[k] = est.propagate(gyr[k], dt)
                report.bridged.append(k)
                last = k
            except ValueError:
                x[k] = x[k - 1]
                report.skipped.append(k)
        b[k] = _bias(est)
        if progress is not None and k % 5000 == 0:
            progress(k)
    return x, b, report


def run_ekf_log(log, kind):
    """MEKF or AEKF on a log (TRIAD start, noise :data:`EKF_REAL_NOISE`)."""
    cfg = preset("default", frame=log.frame)
    h = initial.field_from_sample(log.acc[0], log.mag[0], cfg.up(), cfg.north())
    q0 = initial.triad(log.acc[0], log.mag[0], h, cfg.up())
    P0 = np.diag([0.1] * 3 + [1e-4] * 3) if kind == "mekf" else np.diag([0.03] * 4 + [1e-4] * 3)
    return ekf_run(kind, q0, P0, log.gyr, log.acc, log.mag, np.diff(log.t), cfg.gravity(), h, EKF_REAL_NOISE)[0]


def estimate(name, log, engine="c", real="double", changes=None):
    """Quaternions (N, 4), body → N, of estimator ``name`` on ``log`` (``changes``:
    :func:`config_for`)."""
    if name in OURS:
        return run_ours(log, config_for(name, log, changes), engine, real)[0][:, :4]
    if name in ("mekf", "aekf"):
        return run_ekf_log(log, name)
    return run_peer(name, log)


def model_quaternions(model, log, engine="c", real="double", params=None):
    """Quaternions (N, 4) of a toolkit model on ``log`` (``toolkit.logs.run_model_log``)."""
    from ..toolkit.logs import run_model_log

    return run_model_log(model, log, engine, real, params)[0][:, model.slices()[model.quaternion_block.name]]


def score(log, q):
    """The BROAD figures of one run (degrees)."""
    if log.q_ref is None:
        raise ValueError(f"{log.name}: no reference quaternion to score against")
    total, incl, head = metrics.error_angles(q, log.q_ref)
    mask = log.movement if log.movement is not None else np.ones(len(log), bool)
    return {"total_rmse_deg": metrics.rmse(total, mask), "heading_rmse_deg": metrics.rmse(head, mask),
            "inclination_rmse_deg": metrics.rmse(incl, mask)}


def bench(logs, estimators=ESTIMATORS, engine="c", real="double", progress=None, resample=1, models=(),
          model_params=None, changes=None):
    """``{"trials": {TRIAL: {EST: FIGURES}}, "groups": {...}, "seconds": {EST: s}}``;
    each log first taken at ``1/resample`` of its rate (:func:`data.resample`);
    ``models``: toolkit models run beside the estimators, each under its name (``NAME
    (model)`` where an estimator has that name: the built-in model file is
    ``epahrs``), with ``model_params[name]`` over its defaults; ``changes``: fields of
    the ``epahrs`` row's preset (:func:`config_for`)."""
    for name in estimators:
        if name not in ESTIMATORS:
            raise ValueError(f"unknown estimator {name!r}; choose from {', '.join(ESTIMATORS)}")
    model_params = model_params or {}
    by_name = {(f"{m.name} (model)" if m.name in estimators else m.name): m for m in models}
    model_params = {label: model_params.get(m.name) for label, m in by_name.items()}
    estimators = list(estimators) + list(by_name)
    logs = [data.resample(log, resample) for log in logs]
    out = {"trials": {}, "groups": {}, "seconds": {name: 0.0 for name in estimators},
           "engine": engine, "real": real, "resample": resample,
           "rate_hz": float(np.mean([log.rate for log in logs])) if logs else None}
    for log in logs:
        row = {}
        for name in estimators:
            t0 = time.perf_counter()
            row[name] = score(log, estimate(name, log, engine, real, changes) if name not in by_name
                              else model_quaternions(by_name[name], log, engine, real,
                                                     (model_params or {}).get(name)))
            out["seconds"][name] += time.perf_counter() - t0
            if progress is not None:
                progress(log.name, name)
        out["trials"][log.name] = row
    for group in GROUPS:
        members = [t for t in out["trials"] if group == "all" or group_of(t) == group]
        if not members:
            continue
        out["groups"][group] = {
            name: {k: float(np.mean([out["trials"][t][name][k] for t in members]))
                   for k in ("total_rmse_deg", "heading_rmse_deg", "inclination_rmse_deg")}
            for name in estimators
        }
    return out


def format_bench(res):
    """Per-trial rows and group means, ``total/heading/inclination`` per estimator."""
    names = list(next(iter(res["trials"].values())).keys())
    w = max(21, max(len(n) for n in names) + 2)
    rate = f", resampled by {res['resample']} to {res['rate_hz']:.1f} Hz" if res.get("resample", 1) > 1 else ""
    lines = [f"total/heading/inclination RMSE in degrees (BROAD metric, movement samples{rate})", "",
             f"{'trial':<34}" + "".join(f"{n:>{w}}" for n in names)]

    def cells(row):
        return "".join(f"{row[n]['total_rmse_deg']:.2f}/{row[n]['heading_rmse_deg']:.2f}/"
                       f"{row[n]['inclination_rmse_deg']:.2f}".rjust(w) for n in names)

    for trial, row in res["trials"].items():
        lines.append(f"{trial:<34}" + cells(row))
    lines.append("")
    for group, row in res["groups"].items():
        lines.append(f"{'mean ' + group:<34}" + cells(row))
    lines.append("")
    lines.append(f"seconds ({res['engine']} engine, {res['real']}): "
                 + ", ".join(f"{n} {s:.1f}" for n, s in res["seconds"].items()))
    return "\n".join(lines)


#: Rows formatted at once by :func:`write_estimates_csv` (a bound on its extra memory).
CSV_CHUNK = 20_000


def write_estimates_csv(path, t, x, bias):
    """``t,qw,qx,qy,qz,ax,ay,az,bx,by,bz``, one row per sample (``%.10g``), written
    atomically, :data:`CSV_CHUNK` rows per formatting call."""
    row = ",".join(["%.10g"] * 11) + "\n"
    with atomic_open(path) as fh:
        fh.write("t,qw,qx,qy,qz,ax,ay,az,bx,by,bz\n")
        for start in range(0, len(t), CSV_CHUNK):
            block = np.column_stack([t[start:start + CSV_CHUNK], x[start:start + CSV_CHUNK],
                                     bias[start:start + CSV_CHUNK]])
            fh.write((row * len(block)) % tuple(block.ravel().tolist()))
