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
         params=None, solvers=("ipopt", "python")):
    """``{engine: (N, nx) estimates}`` for ``ipopt``, ``python`` (the Gauss-Newton
    solver; those of ``solvers``) and the C in each of ``reals``, all from the same
    start; the first ``samples`` updates (all when ``None``); ``params`` over
    :func:`scenario_params`."""
    scn = scenarios.scenario(scenario)
    rec = scn.recording
    n = len(rec.t) if samples is None else min(len(rec.t), samples + 1)
    params = {**scenario_params(model, config, rec.frame), **(params or {})}
    engines = {name: ModelEstimator(model, "embedded" if name == "python" else "ipopt", params) for name in solvers}
    engines.update({f"c_{real}": CModel(model, real, params) for real in reals})
    out = {}
    for name, est in engines.items():
        est.init(x=start(model, scn), h=rec.h)
        out[name] = est.run(rec.gyr[1:n], rec.acc[1:n], rec.mag[1:n], rec.dt,
                            progress=None if progress is None else (lambda k, name=name: progress(name, k))).x
    return out


def log_runs(model, log, samples=None, reals=("double", "float"), progress=None, params=None,
             solvers=("ipopt", "python")):
    """``{engine: (N, nx) estimates}`` as :func:`runs`, on ``log`` (a
    :class:`~epahrs.data.log.Log`) by the rule of ``epahrs run --model``
    (``engines.runs.run_log``: started on the first sample it can start on, a refused
    sample bridged by the gyro, else skipped); its first ``samples + 1`` samples (all
    when ``None``)."""
    n = len(log) if samples is None else min(len(log), samples + 1)
    head = dataclasses.replace(log, **{f: getattr(log, f)[:n] for f in ("t", "gyr", "acc", "mag")},
                               q_ref=None, movement=None)
    engines = [(name, name, None) for name in solvers] + [(f"c_{r}", "c", r) for r in reals]
    out = {}
    for name, engine, real in engines:
        out[name] = run_log(model, head, engine, real or "double", params,
                           None if progress is None else (lambda k, name=name: progress(name, k)))[0][1:]
    return out


#: The solver settings of the diagnosis's converged Python run (:func:`diagnosis`).
CONVERGED = {"solve_tol": 1e-12, "solve_max_iter": 50}


def diagnosis(model, res, real, rerun):
    """Why the C of a failed comparison is far from IPOPT, and what to try: the larger of
    its two parts, the C against the Python run of the same solver and that run against
    IPOPT; for the second, the Python run again converged (:data:`CONVERGED`, ``rerun(params)``
    returns its estimates): if that closes most of the gap, the stopping rule stops
    early; if not, the runs part at a discontinuity, named by the sample where the
    difference grows most."""
    q = model.slices()[model.quaternion_block.name]

    def angle(a, b):
        return metrics.error_angles(a[:, q], b[:, q])[0]

    c_py, py_ip = angle(res[f"c_{real}"], res["python"]).max(), angle(res["python"], res["ipopt"]).max()
    if c_py > py_ip:
        if real == "float":
            return (f"largest part: the float C against the Python run of the same solver ({c_py:.3g} deg; the "
                    f"Python run is {py_ip:.3g} deg from IPOPT): float's precision; try the double build")
        return (f"largest part: the C against the Python run of the same solver ({c_py:.3g} deg; the Python run "
                f"is {py_ip:.3g} deg from IPOPT): the generated C does not compute what the model says; "
                "please report it with the model file")
    converged = angle(rerun(CONVERGED), res["ipopt"])
    if converged.max() <= 0.5 * py_ip:
        return (f"largest part: the Gauss-Newton loop stops early ({py_ip:.3g} deg from IPOPT; converged to "
                f"solve_tol 1e-12 it is {converged.max():.3g} deg): try model.solver(min_steps=2) if the model "
                "sets min_steps=1 (a robust loss or a residual strongly nonlinear in a block converges linearly), "
                "else a smaller solve_tol or more solve_max_iter")
    err = angle(res["python"], res["ipopt"])
    k = int(np.argmax(np.diff(err))) + 1 if len(err) > 1 else 0
    return (f"largest part: the solution itself ({py_ip:.3g} deg from IPOPT, {converged.max():.3g} deg converged): "
            f"the runs part most at sample {k} ({err[k - 1] if k else 0:.3g} -> {err[k]:.3g} deg), where a gate, "
            "a clamp or an if_else of the model may fall on either side for the two solutions; make it smooth "
            "(smax, smin, a ramp) or look at the signals there")


def compare_model(model, scenario="paper-sim", real="double", config="scenarios", samples=None, progress=None,
                  params=None, log=None):
    """The figures of ``epahrs compare --model``: ``max_angle_diff_deg`` (the C against
    IPOPT), ``max_quat_diff_vs_python`` (the C against the Python run of the same
    solver), ``ok`` within :data:`TOLERANCE_DEG` (and, in double,
    :data:`TOLERANCE_VS_PYTHON`), and when not, ``diagnosis`` (:func:`diagnosis`); on
    ``log`` (:func:`log_runs`) if given, else on ``scenario`` with the parameters of
    preset ``config``."""
    if log is None:
        res = runs(model, scenario, config, samples, (real,), progress, params)

        def rerun(solver):
            return runs(model, scenario, config, samples, (), params={**(params or {}), **solver},
                        solvers=("python",))["python"]
    else:
        res = log_runs(model, log, samples, (real,), progress, params)
        scenario, config = log.name, None

        def rerun(solver):
            return log_runs(model, log, samples, (), params={**(params or {}), **solver},
                            solvers=("python",))["python"]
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
    if not out["ok"]:
        out["diagnosis"] = diagnosis(model, res, real, rerun)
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
        "  OK" if r["ok"] else f"  FAIL: {r['diagnosis']}"])
