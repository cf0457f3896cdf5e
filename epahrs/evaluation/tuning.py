"""``epahrs tune``: the search behind the ``default`` preset. One parameter set for
every trial and every rate: each candidate runs on every log at each resampling
factor (``data.resample``), scored by the mean total RMSE of the BROAD metric at each
rate; candidates are ranked by the mean of those over the rates (ranked by the worst
rate alone, the slowest rate would decide everything)."""

from __future__ import annotations

import itertools

import numpy as np

from ..config import preset
from .bench import run_ours, score
from ..data.readers import resample

#: The resampling factors of the search (BROAD's 285.7 Hz down to 47.6 Hz).
FACTORS = (1, 2, 3, 6)
#: The grid: the tilt and heading time constants and the accelerometer's low-pass in N,
#: each at ½, 1 and 2 times the default preset's value.
GRID = {"tau_acc": (0.8, 1.6, 3.2), "tau_mag": (7.5, 15.0, 30.0), "acc_lowpass_tau": (1.5, 3.0, 6.0)}
#: The parameters the sensitivity table varies (×½ and ×2).
TUNED = ("tau_acc", "tau_mag", "acc_lowpass_tau", "start_tau_acc", "accel_tau")
FIGURES = ("total_rmse_deg", "heading_rmse_deg", "inclination_rmse_deg")


def evaluate(logs, changes, factors=FACTORS, engine="c"):
    """The default preset with ``changes`` on every log at every factor:
    ``{**changes, "by_factor": {K: {figure: mean over logs}}, "mean_total_deg": ...,
    "worst_total_deg": ...}``."""
    by_factor = {}
    for k in factors:
        figs = []
        for log in logs:
            low = resample(log, k)
            figs.append(score(low, run_ours(low, preset("default", frame=low.frame, **changes), engine)[0][:, :4]))
        by_factor[k] = {f: float(np.mean([g[f] for g in figs])) for f in FIGURES}
    totals = [v["total_rmse_deg"] for v in by_factor.values()]
    return {**changes, "by_factor": by_factor, "mean_total_deg": float(np.mean(totals)), "worst_total_deg": max(totals)}


def tune(logs, grid=GRID, factors=FACTORS, engine="c", progress=None):
    """Every grid point (:func:`evaluate`); rows sorted by their mean over the rates."""
    rows = []
    names = list(grid)
    for values in itertools.product(*(grid[n] for n in names)):
        row = evaluate(logs, dict(zip(names, values)), factors, engine)
        rows.append(row)
        if progress is not None:
            progress(row)
    return sorted(rows, key=lambda r: r["mean_total_deg"])


def sensitivity(logs, names=TUNED, factors=FACTORS, engine="c", progress=None):
    """The default preset, then each parameter of ``names`` at ½ and 2× its value."""
    base = preset("default")
    rows = [evaluate(logs, {}, factors, engine)]
    if progress is not None:
        progress(rows[0])
    for name in names:
        for scale in (0.5, 2.0):
            row = evaluate(logs, {name: getattr(base, name) * scale}, factors, engine)
            rows.append(row)
            if progress is not None:
                progress(row)
    return rows
