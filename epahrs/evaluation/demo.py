"""``epahrs demo``: the paper's scenarios for every method, a table, JSON and plots."""

from __future__ import annotations

import math
import os
import time

import numpy as np
from tqdm import tqdm

from ..config import preset
from ..codegen.build import c_compiler_available
from ..symbolic.sensors import G0
from . import metrics, plots
from ..data import scenarios
from .methods import run_c, run_ekf, run_epahrs
from ..data.simulator import Noise

#: (label, preset, solver) of the project's estimator; the EKFs are added by name.
EPAHRS_METHODS = (
    ("epahrs/ipopt", "scenarios", "ipopt"),
    ("epahrs/embedded", "scenarios", "embedded"),
    ("epahrs-paper/ipopt", "paper", "ipopt"),
    ("epahrs-paper/embedded", "paper", "embedded"),
)
EKF_METHODS = ("mekf", "aekf")
EXTREME_ERRORS_DEG = (90.0, 180.0)


def _progress(label, total):
    bar = tqdm(total=total, desc=label, unit="sample", leave=False, mininterval=1.0)
    done = [0]

    def step(n):
        bar.update(n - done[0])
        done[0] = n

    return bar, step


def _embedded(scn, config):
    """The embedded solver on a scenario: its C (equal to the Python run to 1e-12,
    ``tests/test_codegen.py``) where a compiler is, else the Python run."""
    return run_c(scn, config) if c_compiler_available() else run_epahrs(scn, config, "embedded")


def run_methods(scn, ipopt=True, show_progress=True):
    """All methods on one scenario: ``{label: Estimates}``."""
    out = {}
    for label, preset_name, solver in EPAHRS_METHODS:
        if solver == "ipopt" and not ipopt:
            continue
        bar, step = _progress(f"{scn.name} {label}", len(scn.recording.t) - 1) if show_progress else (None, None)
        out[label] = run_epahrs(scn, preset_name, solver, progress=step, check_embedded=solver == "ipopt")
        if bar is not None:
            bar.close()
    for kind in EKF_METHODS:
        out[kind] = run_ekf(scn, kind)
    if ipopt and c_compiler_available():
        for real in ("double", "float"):
            out[f"epahrs/C {real}"] = run_c(scn, "scenarios", real)
    return out


def embedded_ipopt_angle(estimates, preset_label):
    """Worst attitude difference (deg) between the embedded and the IPOPT whole runs."""
    ip, em = estimates[f"{preset_label}/ipopt"], estimates[f"{preset_label}/embedded"]
    return float(metrics.error_angles(em.q, ip.q)[0].max())


def run_demo(outdir="out", show_progress=True, seconds=None):
    """Run everything; returns the results dict (also what ``--json`` writes).
    ``seconds``: every scenario cut to its first ``seconds`` (a quick look; the README's
    figures are those of the whole scenarios)."""
    if seconds is not None and not (math.isfinite(seconds) and seconds >= 1.0):
        raise ValueError(f"--seconds must be a number of seconds >= 1, got {seconds!r}")
    os.makedirs(outdir, exist_ok=True)
    results = {"scenarios": {}, "extreme_initial_errors": {}, "seconds": seconds}
    figures = {"paper-sim": "fig2_paper_sim.png", "paper-exp": "fig4_paper_exp.png"}
    cut = {} if seconds is None else {"duration": float(seconds)}
    for name in ("paper-sim", "paper-exp"):
        scn = scenarios.scenario(name, **cut)
        rec = scn.recording
        t0 = time.perf_counter()
        est = run_methods(scn, show_progress=show_progress)
        entry = {
            "description": scn.description,
            "score_from_s": scn.score_from,
            "samples": len(rec.t),
            "methods": {k: metrics.summary(rec.t, e.q, rec.q, scn.score_from) for k, e in est.items()},
            "max_embedded_ipopt_angle_deg_by_preset": {
                p: embedded_ipopt_angle(est, p) for p in ("epahrs", "epahrs-paper")
            },
            "max_embedded_ipopt_diff_per_sample_by_preset": {
                p: est[f"{p}/ipopt"].max_embedded_diff for p in ("epahrs", "epahrs-paper")
            },
            "ipopt_failures": sum(e.ipopt_failures for e in est.values()),
            "final_bias_error_rad_s": {
                k: float(np.linalg.norm(e.bias[-1] - rec.bias[-1])) for k, e in est.items()
            },
            "seconds": time.perf_counter() - t0,
        }
        entry["max_c_ipopt_angle_deg"] = {
            real: float(metrics.error_angles(est[f"epahrs/C {real}"].q, est["epahrs/ipopt"].q)[0].max())
            for real in ("double", "float") if f"epahrs/C {real}" in est
        }
        entry["plot"] = plots.scenario_figure(scn, est, "epahrs/ipopt", os.path.join(outdir, figures[name]))
        results["scenarios"][name] = entry
    results["paper_readings"] = paper_readings(cut)
    results["non_weak_acceleration"] = non_weak_acceleration(cut)
    results["constant_bias"] = constant_bias(cut)
    for err in EXTREME_ERRORS_DEG:
        scn = scenarios.paper_sim(init_error_deg=err, **cut)
        est = run_methods(scn, ipopt=False, show_progress=False)
        rec = scn.recording
        results["extreme_initial_errors"][f"{err:g}"] = {
            k: metrics.summary(rec.t, e.q, rec.q, scn.score_from) for k, e in est.items()
        }
    return results


#: The readings of the paper's prediction (§4), each the paper preset with its
#: ``prediction`` and ``accel_tau``: the whole state by the natural spline through the
#: last estimates (the literal reading), the quaternion by the kinematic propagation and
#: the acceleration by the spline, and the kinematic propagation of the last estimate with
#: its acceleration held (the ``paper`` preset).
PAPER_READINGS = {
    "spline (whole state)": {"prediction": "spline"},
    "kinematic q, spline a": {"prediction": "gyro+spline"},
    "kinematic q, a held (paper)": {"prediction": "gyro", "accel_tau": math.inf},
}


#: deg: the paper's method trusts the accelerometer fully, so paper-sim's 1 m/s²
#: acceleration alone tilts it by up to atan(1/9.81) = 5.8°: it "converges" below this.
READING_SETTLE_DEG = 10.0


def paper_readings(cut=None):
    """The paper's method under each reading of its prediction (:data:`PAPER_READINGS`)
    on both scenarios and from 180° (``cut``: the scenarios' ``duration``): the figures
    of :func:`metrics.summary`, and the time after which the error stays below
    :data:`READING_SETTLE_DEG`."""
    cut = cut or {}
    out = {}
    for label, changes in PAPER_READINGS.items():
        cfg = preset("paper", **changes)
        out[label] = {}
        for name, scn in (("paper-sim", scenarios.paper_sim(**cut)), ("paper-exp", scenarios.paper_exp(**cut)),
                          ("paper-sim 180°", scenarios.paper_sim(init_error_deg=180.0, **cut))):
            rec = scn.recording
            est = _embedded(scn, cfg)
            fig = metrics.summary(rec.t, est.q, rec.q, scn.score_from)
            settle = metrics.convergence_time(rec.t, metrics.error_angles(est.q, rec.q)[0], READING_SETTLE_DEG)
            fig["settle_time_s"] = None if settle is None else settle - float(rec.t[0])
            out[label][name] = fig
    return out


def non_weak_acceleration(cut=None):
    """paper-exp with the constant 2 m/s² offset alone: mean inclination error after
    the return, per method, against the 11.52° tilt that explains the offset."""
    scn = scenarios.paper_exp(sine=0.0, **(cut or {}))
    rec = scn.recording
    mask = rec.t >= scn.score_from
    runs = {
        "epahrs": lambda: _embedded(scn, "scenarios"),
        "epahrs (heading-only mag)": lambda: _embedded(scn, preset("scenarios", w_mag=0.0)),
        "epahrs-paper": lambda: _embedded(scn, "paper"),
        "mekf": lambda: run_ekf(scn, "mekf"),
        "aekf": lambda: run_ekf(scn, "aekf"),
    }
    out = {"unexplained_tilt_deg": math.degrees(math.atan2(2.0, G0)), "mean_inclination_deg": {}}
    for label, run in runs.items():
        out["mean_inclination_deg"][label] = float(np.mean(metrics.error_angles(run().q, rec.q)[1][mask]))
    return out


def constant_bias(cut=None):
    """paper-sim without acceleration and with a constant gyro bias: the bias error
    of each method after 60 s (or the scenario's ``duration`` in ``cut``)."""
    noise = Noise(bias_tau=math.inf, bias_drive=0.0)
    scn = scenarios.paper_sim(init_error_deg=0.0, accel=False, noise=noise, **(cut or {}))
    rec = scn.recording
    est = {"epahrs": _embedded(scn, "scenarios"), "mekf": run_ekf(scn, "mekf"), "aekf": run_ekf(scn, "aekf")}
    return {
        "initial_bias_rad_s": float(np.linalg.norm(rec.bias[0])),
        "bias_error_after_60s_rad_s": {k: float(np.linalg.norm(e.bias[-1] - rec.bias[-1])) for k, e in est.items()},
    }


def _fmt(v, spec=".2f", unit=""):
    return "never" if v is None else format(v, spec) + unit


def format_tables(results):
    """The demo's tables as plain text (also pasted into the README)."""
    lines = []
    for name, entry in results["scenarios"].items():
        lines.append(f"{name}: {entry['description']}; RMSE over t >= {entry['score_from_s']:g} s, "
                     f"{entry['samples']} samples")
        lines.append(f"  {'method':<22}{'total°':>8}{'incl°':>8}{'head°':>8}{'conv. s':>9}{'|υ err| rad/s':>15}")
        for method, m in entry["methods"].items():
            lines.append(
                f"  {method:<22}{m['rmse_total_deg']:>8.2f}{m['rmse_inclination_deg']:>8.2f}"
                f"{m['rmse_heading_deg']:>8.2f}{_fmt(m['convergence_time_s']):>9}"
                f"{entry['final_bias_error_rad_s'][method]:>15.4f}"
            )
        diffs = ", ".join(f"{p} {d:.1e}" for p, d in entry["max_embedded_ipopt_diff_per_sample_by_preset"].items())
        lines.append(f"  max |x_embedded - x_ipopt|, same problem at every sample: {diffs}")
        diffs = ", ".join(f"{p} {d:.1e}°" for p, d in entry["max_embedded_ipopt_angle_deg_by_preset"].items())
        lines.append(f"  worst attitude difference embedded vs IPOPT, two whole runs: {diffs}")
        c_diffs = ", ".join(f"{real} {d:.1e}°" for real, d in entry["max_c_ipopt_angle_deg"].items())
        lines.append(f"  worst attitude difference generated C vs IPOPT, whole run: {c_diffs or 'no C compiler'}")
        lines.append(f"  IPOPT failures: {entry['ipopt_failures']}")
        lines.append("")
    lines.append("Readings of the paper's prediction (paper preset, embedded solver): total RMSE in deg / "
                 f"time after which the error stays < {READING_SETTLE_DEG:g}° in s")
    cases = list(next(iter(results["paper_readings"].values())))
    lines.append(f"  {'reading':<30}" + "".join(f"{c:>22}" for c in cases))
    for label, row in results["paper_readings"].items():
        cells = "".join(f"{format(row[c]['rmse_total_deg'], '.2f') + ' / ' + _fmt(row[c]['settle_time_s'], '.2f', ' s'):>22}"
                        for c in cases)
        lines.append(f"  {label:<30}{cells}")
    lines.append("")
    nwa = results["non_weak_acceleration"]
    lines.append(f"Non-weak acceleration (paper-exp, constant 2 m/s² offset alone; it is a tilt of "
                 f"{nwa['unexplained_tilt_deg']:.2f}° if nothing absorbs it): mean inclination error after the return")
    for label, v in nwa["mean_inclination_deg"].items():
        lines.append(f"  {label:<28}{v:>7.2f}°")
    cb = results["constant_bias"]
    lines.append(f"\nConstant gyro bias |υ| = {cb['initial_bias_rad_s']:.4f} rad/s (paper-sim, no acceleration): "
                 "bias error after 60 s")
    for label, v in cb["bias_error_after_60s_rad_s"].items():
        lines.append(f"  {label:<28}{v:>10.2e} rad/s")
    lines.append("")
    lines.append("Extreme initial errors (paper-sim): convergence time in s (total error stays < 2°), "
                 "RMSE after 30 s in deg")
    methods = list(next(iter(results["extreme_initial_errors"].values())).keys())
    lines.append(f"  {'start':<8}" + "".join(f"{m:>22}" for m in methods))
    for err, row in results["extreme_initial_errors"].items():
        cells = "".join(
            f"{_fmt(row[m]['convergence_time_s'], '.1f', ' s') + ' / ' + format(row[m]['rmse_total_deg'], '.2f'):>22}"
            for m in methods
        )
        lines.append(f"  {err + '°':<8}{cells}")
    return "\n".join(lines)
