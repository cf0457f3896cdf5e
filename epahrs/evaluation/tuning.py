"""``epahrs tune``: the grid search that set the ``broad`` preset (one parameter set
for all trials, scored by the mean total RMSE of the BROAD metric)."""

from __future__ import annotations

import itertools

import numpy as np

from ..config import preset
from .bench import run_ours, score

#: The grid around the ``broad`` preset: μ (per sample at 285.7 Hz), the heading
#: weight, and the inertial low-pass of the accelerometer (``inf``: off).
GRID = {"mu": (2e-4, 5e-4, 1e-3), "w_head": (0.22, 0.32, 0.5), "acc_lowpass_tau": (float("inf"), 3.0)}


def tune(logs, grid=GRID, engine="c", progress=None):
    """Every grid point on every log; rows sorted by mean total RMSE."""
    rows = []
    names = list(grid)
    for values in itertools.product(*(grid[n] for n in names)):
        changes = dict(zip(names, values))
        figs = [score(log, run_ours(log, preset("broad", frame=log.frame, **changes), engine)[0][:, :4])
                for log in logs]
        row = {**changes, **{k: float(np.mean([f[k] for f in figs]))
                             for k in ("total_rmse_deg", "heading_rmse_deg", "inclination_rmse_deg")}}
        rows.append(row)
        if progress is not None:
            progress(row)
    return sorted(rows, key=lambda r: r["total_rmse_deg"])
