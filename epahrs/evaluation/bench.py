"""``epahrs run`` and ``epahrs bench``: the estimators on recorded logs, scored with
the BROAD metric (RMSE over the movement samples, NaN reference samples dropped)."""

from __future__ import annotations

import time

import numpy as np

from ..config import preset
from ..symbolic import initial
from ..models.default import model_of, params_of
from ..engines.runs import run_from_start, run_log, smooth_log
from ..data import readers
from ..data.perturb import perturb
from ..data.readers import group_of
from . import acceleration, metrics
from .methods import ekf_run, make_ours
from .peers import PEERS, run_peer

OURS = ("epahrs", "epahrs-paper")
EKFS = ("mekf", "aekf")
ESTIMATORS = OURS + EKFS + PEERS
#: The acausal estimates (``epahrs bench --smooth``): epahrs's smoother
#: (``engines.smoother``) and VQF's ``offlineVQF``.
SMOOTHERS = ("epahrs-smooth", "vqf-offline")
KNOWN = ESTIMATORS + SMOOTHERS
GROUPS = ("all", "undisturbed", "disturbed")
#: The rows whose calibration's harm ``bench`` reports (:func:`format_harm`).
CALIBRATED = ("epahrs", "epahrs-smooth")
#: Noise settings of the EKFs on real data (per sample): gyro, accelerometer (with
#: room for motion), unit magnetometer, bias drive, bias decay rate.
EKF_REAL_NOISE = np.array([0.005, 0.5, 0.05, 1e-6, 0.0])


def config_for(name, log, changes=None):
    """``epahrs``: the default preset (tuned on real data) with ``changes``
    (``{field: value}``); ``epahrs-paper``: the paper's method."""
    if name == "epahrs":
        return preset("default", **{"frame": log.frame, **(changes or {})})
    return preset("paper", frame=log.frame)


def run_ours(log, config, engine="c", real="double", progress=None, signals=("bias",)):
    """The built-in model with the parameters of ``config`` (``methods.make_ours``) on
    ``log``: started and run by the rule of ``epahrs run``
    (``engines.runs.run_from_start``). Returns ``(x (N, 7), {signal: rows}, outcome)``."""
    return run_from_start(make_ours(config, engine, real), log, progress, signals)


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
    if name == "epahrs-smooth":
        config = config_for("epahrs", log, changes)
        return smooth_log(model_of(config), log, engine, real, params_of(config))[0][:, :4]
    if name in EKFS:
        return run_ekf_log(log, name)
    return run_peer(name, log)


def model_quaternions(model, log, engine="c", real="double", params=None):
    """Quaternions (N, 4) of a toolkit model on ``log`` (``engines.runs.run_log``)."""
    return run_log(model, log, engine, real, params)[0][:, model.slices()[model.quaternion_block.name]]


def score(log, q):
    """The BROAD figures of one run (degrees)."""
    if log.q_ref is None:
        raise ValueError(f"{log.name}: no reference quaternion to score against")
    total, incl, head = metrics.error_angles(q, log.q_ref)
    mask = log.movement if log.movement is not None else np.ones(len(log), bool)
    return {"total_rmse_deg": metrics.rmse(total, mask), "heading_rmse_deg": metrics.rmse(head, mask),
            "inclination_rmse_deg": metrics.rmse(incl, mask)}


def bench(logs, estimators=ESTIMATORS, engine="c", real="double", progress=None, resample=1, models=(),
          model_params=None, changes=None, perturbation=None):
    """``{"trials": {TRIAL: {EST: FIGURES}}, "groups": {...}, "seconds": {EST: s}}``;
    each log first taken at ``1/resample`` of its rate (:func:`~epahrs.data.readers.resample`), then
    perturbed (``perturbation``: :func:`~epahrs.data.perturb.perturb`);
    ``models``: toolkit models run beside the estimators, each under its name (``NAME
    (model)`` where an estimator has that name: the built-in model file is
    ``epahrs``), with ``model_params[name]`` over its defaults; ``changes``: fields of
    the ``epahrs`` row's preset (:func:`config_for`)."""
    for name in estimators:
        if name not in KNOWN:
            raise ValueError(f"unknown estimator {name!r}; choose from {', '.join(KNOWN)}")
    model_params = model_params or {}
    by_name = {(f"{m.name} (model)" if m.name in estimators else m.name): m for m in models}
    model_params = {label: model_params.get(m.name) for label, m in by_name.items()}
    estimators = list(estimators) + list(by_name)
    logs = [perturb(readers.resample(log, resample), perturbation) for log in logs]
    gaps = any(np.isnan(log.mag).any() for log in logs)
    skipped = {name: "needs a magnetometer at every sample" for name in estimators if gaps and name in EKFS}
    estimators = [name for name in estimators if name not in skipped]
    out = {"trials": {}, "groups": {}, "skipped": skipped, "seconds": {name: 0.0 for name in estimators},
           "engine": engine, "real": real, "resample": resample, "perturbation": perturbation,
           "rate_hz": float(np.mean([log.rate for log in logs])) if logs else None}
    calibrated = [name for name in CALIBRATED if name in estimators and calibrates(changes)]
    out["harm"] = {name: {} for name in calibrated}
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
        for name in calibrated:
            off = score(log, estimate(name, log, engine, real, {**(changes or {}), "mag_cal": False}))
            out["harm"][name][log.name] = row[name]["total_rmse_deg"] / off["total_rmse_deg"]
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


def calibrates(changes=None):
    """Whether the ``epahrs`` row's preset with ``changes`` calibrates the magnetometer
    online (``mag_cal``)."""
    return bool(preset("default", **(changes or {})).mag_cal)


def format_harm(res):
    """The calibration's harm (``res["harm"]`` of :func:`bench`): per trial the total
    RMSE over the same row's with ``mag_cal=false``, and the worst trial."""
    lines = []
    for name, ratios in res.get("harm", {}).items():
        if not ratios:
            continue
        worst = max(ratios, key=ratios.get)
        lines.append(f"calibration's harm, {name} / {name} with mag_cal=false (total RMSE): "
                     + "  ".join(f"{t[:2]} {r:.3f}" for t, r in ratios.items())
                     + f"; worst {ratios[worst]:.3f} ({worst})")
    return "\n".join(lines)


def format_cases(results):
    """One line per case of several (``bench --perturb magnetic``): the mean total of
    each row, and the calibration's worst harm."""
    names = list(next(iter(next(iter(results.values()))["trials"].values())))
    w = max(12, max(len(n) for n in names) + 2)
    lines = ["mean total RMSE in degrees per case (8 trials each), and the calibration's worst harm", "",
             f"{'case':<24}" + "".join(f"{n:>{w}}" for n in names) + "   worst harm"]
    for case, res in results.items():
        harm = [(r, name, t) for name, ratios in res.get("harm", {}).items() for t, r in ratios.items()]
        worst = f"   {max(harm)[0]:.3f} ({max(harm)[1]}, {max(harm)[2][:2]})" if harm else "   (calibration off)"
        lines.append(f"{str(case):<24}" + "".join(f"{res['groups']['all'][n]['total_rmse_deg']:>{w}.2f}"
                                                    for n in names) + worst)
    return "\n".join(lines)


def acceleration_bench(logs, estimators=("epahrs",) + PEERS, engine="c", real="double", progress=None, resample=1):
    """``epahrs bench --acceleration``: the inertial acceleration on the logs with
    reference positions (``evaluation.acceleration``), each log first at ``1/resample``
    of its rate. Rows: ``epahrs`` and ``epahrs-paper`` their reported acceleration (the
    block ``acceleration``, in N) and ``NAME C(q)f+g`` the one each estimator's attitude
    implies, ``reference C(q)f+g`` the optical attitude's; ``truth`` the truth's own
    RMS. ``{"trials": {TRIAL: {ROW: m/s²}}, "mean": {ROW: m/s²}}``."""
    logs = [readers.resample(log, resample) for log in logs if log.pos is not None]
    if not logs:
        raise ValueError("no trial has reference positions (opt_pos) to score the acceleration against")
    out = {"trials": {}, "resample": resample, "engine": engine, "real": real,
           "rate_hz": float(np.mean([log.rate for log in logs]))}
    for log in logs:
        rows = {}
        for name in estimators:
            if name in OURS:
                x = run_ours(log, config_for(name, log), engine, real)[0]
                rows[name] = x[:, 4:7]
                q = x[:, :4]
            else:
                q = estimate(name, log, engine, real)
            rows[f"{name} C(q)f+g"] = acceleration.from_attitude(q, log.acc)
            if progress is not None:
                progress(log.name, name)
        rows["reference C(q)f+g"] = acceleration.from_attitude(log.q_ref, log.acc)
        scored = acceleration.score_log(log, rows)
        scored["truth"] = scored.pop("truth_rms")
        out["trials"][log.name] = scored
    names = list(next(iter(out["trials"].values())))
    out["mean"] = {n: float(np.mean([row[n] for row in out["trials"].values()])) for n in names}
    return out


def format_acceleration(res):
    """Per-trial and mean RMS errors of the acceleration (m/s²), one row per estimate."""
    trials = list(res["trials"])
    rate = f", resampled by {res['resample']} to {res['rate_hz']:.1f} Hz" if res.get("resample", 1) > 1 else ""
    lines = [f"inertial acceleration in N, RMS vector error in m/s² over the movement samples (truth: optical "
             f"positions, {acceleration.LOWPASS_HZ:g} Hz zero-phase low-pass, twice differentiated{rate})", "",
             f"{'':<24}" + "".join(f"{t[:10]:>11}" for t in trials) + f"{'mean':>11}"]
    for name, mean in res["mean"].items():
        lines.append(f"{name:<24}" + "".join(f"{res['trials'][t][name]:>11.3f}" for t in trials) + f"{mean:>11.3f}")
    return "\n".join(lines)


def format_bench(res):
    """Per-trial rows and group means, ``total/heading/inclination`` per estimator."""
    names = list(next(iter(res["trials"].values())).keys())
    w = max(21, max(len(n) for n in names) + 2)
    rate = f", resampled by {res['resample']} to {res['rate_hz']:.1f} Hz" if res.get("resample", 1) > 1 else ""
    rate += f", perturbed: {res['perturbation']}" if res.get("perturbation") else ""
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
    lines += [f"not run: {name} ({why})" for name, why in res.get("skipped", {}).items()]
    harm = format_harm(res)
    return "\n".join(lines + ([harm] if harm else []))
