"""``epahrs compare --model``: a model's generated C against its IPOPT reference and
against its Python Gauss-Newton run, on a scenario or on the user's own log."""

from __future__ import annotations

import dataclasses

import numpy as np

from ..config import preset
from . import metrics
from ..data import scenarios
from ..engines.estimator import ModelEstimator
from ..engines.clib import CModel
from ..engines.runs import run_log

#: Worst attitude difference of the C to the IPOPT run, degrees.
TOLERANCE_DEG = {"double": 0.01, "float": 0.05}
#: Largest state difference of the double C to the Python run of the same solver.
TOLERANCE_VS_PYTHON = 1e-10


def scenario_params(model, config, frame):
    """The model's parameters for a scenario: those of the parameter table from the
    preset ``config`` (in the scenario's ``frame``), the model's own at their defaults."""
    cfg = preset(config, frame=frame)
    table = {p.name for p in model.parameters} & set(vars(cfg))
    return {name: getattr(cfg, name) for name in table}


def start(model, scn):
    """The scenario's start: the quaternion block at ``scn.q0_est``, every other block 0."""
    x0 = np.zeros(model.nx)
    x0[model.slices()[model.quaternion_block.name]] = scn.q0_est
    return x0


def runs(model, scenario="paper-sim", config="scenarios", samples=None, reals=("double", "float"), progress=None,
         params=None):
    """``{engine: (N, nx) estimates}`` for ``ipopt``, ``python`` (the Gauss-Newton
    solver) and the C in each of ``reals``, all from the same start; the first
    ``samples`` updates (all when ``None``); ``params`` over :func:`scenario_params`."""
    scn = scenarios.scenario(scenario)
    rec = scn.recording
    n = len(rec.t) if samples is None else min(len(rec.t), samples + 1)
    params = {**scenario_params(model, config, rec.frame), **(params or {})}
    engines = {"ipopt": ModelEstimator(model, "ipopt", params), "python": ModelEstimator(model, "embedded", params)}
    engines.update({f"c_{real}": CModel(model, real, params) for real in reals})
    out = {}
    for name, est in engines.items():
        est.init(x=start(model, scn), h=rec.h)
        out[name] = est.run(rec.gyr[1:n], rec.acc[1:n], rec.mag[1:n], rec.dt,
                            progress=None if progress is None else (lambda k, name=name: progress(name, k))).x
    return out


def log_runs(model, log, samples=None, reals=("double", "float"), progress=None, params=None):
    """``{engine: (N, nx) estimates}`` as :func:`runs`, on ``log`` (a
    :class:`~epahrs.data.log.Log`) by the rule of ``epahrs run --model``
    (``engines.runs.run_log``: started on sample 0, a refused sample bridged by
    the gyro, else skipped); its
    first ``samples + 1`` samples (all when ``None``)."""
    n = len(log) if samples is None else min(len(log), samples + 1)
    head = dataclasses.replace(log, **{f: getattr(log, f)[:n] for f in ("t", "gyr", "acc", "mag")},
                               q_ref=None, movement=None)
    engines = [("ipopt", "ipopt", None), ("python", "python", None)] + [(f"c_{r}", "c", r) for r in reals]
    out = {}
    for name, engine, real in engines:
        out[name] = run_log(model, head, engine, real or "double", params,
                           None if progress is None else (lambda k, name=name: progress(name, k)))[0][1:]
    return out


def compare_model(model, scenario="paper-sim", real="double", config="scenarios", samples=None, progress=None,
                  params=None, log=None):
    """The figures of ``epahrs compare --model``: ``max_angle_diff_deg`` (the C against
    IPOPT), ``max_quat_diff_vs_python`` (the C against the Python run of the same
    solver), ``ok`` within :data:`TOLERANCE_DEG` (and, in double,
    :data:`TOLERANCE_VS_PYTHON`); on ``log`` (:func:`log_runs`) if given, else on
    ``scenario`` with the parameters of preset ``config``."""
    if log is None:
        res = runs(model, scenario, config, samples, (real,), progress, params)
    else:
        res = log_runs(model, log, samples, (real,), progress, params)
        scenario, config = log.name, None
    c, q = res[f"c_{real}"], model.slices()[model.quaternion_block.name]
    out = {"model": model.name, "scenario": scenario, "real": real, "config": config, "samples": len(c),
           "reference": "ipopt",
           "max_angle_diff_deg": float(metrics.error_angles(c[:, q], res["ipopt"][:, q])[0].max()),
           "max_angle_diff_python_vs_ipopt_deg": float(metrics.error_angles(res["python"][:, q],
                                                                           res["ipopt"][:, q])[0].max()),
           "max_quat_diff_vs_python": float(np.abs(c[:, q] - res["python"][:, q]).max()),
           "max_state_diff_vs_python": float(np.abs(c - res["python"]).max()),
           "tolerance_deg": TOLERANCE_DEG[real]}
    out["ok"] = out["max_angle_diff_deg"] <= TOLERANCE_DEG[real] and (
        real == "float" or out["max_state_diff_vs_python"] <= TOLERANCE_VS_PYTHON)
    return out


def format_comparison(r, where):
    """What ``epahrs compare`` prints of :func:`compare_model`'s ``r`` (``where``: the
    scenario and preset, or the log)."""
    state = (f" (whole state {r['max_state_diff_vs_python']:.3e}, tolerance {TOLERANCE_VS_PYTHON:g})"
             if r["real"] == "double" else "")
    return "\n".join([
        f"model {r['model']}: generated C ({r['real']}) vs its IPOPT reference and its Python Gauss-Newton run, "
        f"{where}, {r['samples']} samples",
        f"  worst attitude difference, C vs IPOPT       {r['max_angle_diff_deg']:.3e} deg "
        f"(tolerance {r['tolerance_deg']:g})",
        f"  worst attitude difference, Python vs IPOPT  {r['max_angle_diff_python_vs_ipopt_deg']:.3e} deg",
        f"  largest quaternion difference, C vs Python  {r['max_quat_diff_vs_python']:.3e}{state}",
        f"  {'OK' if r['ok'] else 'FAIL'}"])
