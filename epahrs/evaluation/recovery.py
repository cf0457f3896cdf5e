"""Recovery after bursts of bad samples, measured on ``paper-sim``.

The scenario runs twice from the true attitude: clean, and with a burst of bad samples
(0.5 s from t = 40 s, the rotation going on underneath). Each sample goes through the
batch rule of ``epahrs run`` (``engines.runs.run_started``): ``update``; if refused, ``propagate``
(the gyro alone); if that is refused too, the sample is skipped (and the next accepted
one gets the time since the last accepted one). Recovered: from then on the error against the truth, as
a 1-s running RMS, is within :data:`WITHIN_DEG` of the clean run's; the figure is the
number of samples after the burst until then, and the largest difference between the
two runs on the way.

Bursts: all channels NaN (skipped); accelerometer and magnetometer NaN (bridged by the
gyro); the accelerometer at full scale (``acc_range``: left out of the solve); a
magnetometer spike (3× the field and rotated: gated by the field-norm check); the gyro
over range (``gyr_range``: each sample is left out of the prediction and restarts the
start-up schedule, which re-initialises from acc and mag).
"""

from __future__ import annotations

import numpy as np

from ..config import preset
from . import metrics
from ..data import scenarios
from ..engines.runs import run_started
from .methods import make_ours

AT_S, BURST_S = 40.0, 0.5
WITHIN_DEG = 0.25
WINDOW_S = 1.0
BURSTS = ("nan", "nan_acc_mag", "acc_saturated", "mag_spike", "gyro_over_range")


def _corrupt(kind, gyr, acc, mag, config):
    gyr, acc, mag = gyr.copy(), acc.copy(), mag.copy()
    if kind == "nan":
        gyr[:], acc[:], mag[:] = np.nan, np.nan, np.nan
    elif kind == "nan_acc_mag":
        acc[:], mag[:] = np.nan, np.nan
    elif kind == "acc_saturated":
        acc[:] = config.acc_range * np.sign(acc + 1e-9)
    elif kind == "mag_spike":
        mag[:] = 3 * mag[:, [1, 2, 0]]
    elif kind == "gyro_over_range":
        gyr[:, 0] = config.gyr_range
    else:
        raise ValueError(f"unknown burst {kind!r}; choose one of {', '.join(BURSTS)}")
    return gyr, acc, mag


def _running_rms(err, n):
    c = np.cumsum(np.concatenate([[0.0], err**2]))
    out = np.sqrt((c[n:] - c[:-n]) / n)
    return np.concatenate([np.full(n - 1, np.nan), out])


def recovery(kind, engine="c", config="scenarios"):
    """``{samples_to_recover, seconds_to_recover, max_diff_deg, error_before_deg,
    schedule_time_s, run_s}`` of one burst (``samples_to_recover`` is None if it never
    recovers; ``schedule_time_s`` the start-up schedule's clock at the end, the model's
    signal ``time``, which a gyro over-range restarts, and ``run_s`` the run's length)."""
    cfg = preset(config) if isinstance(config, str) else config
    scn = scenarios.paper_sim()
    rec = scn.recording
    k0, k1 = int(AT_S / rec.dt), int((AT_S + BURST_S) / rec.dt)
    gyr, acc, mag = rec.gyr.copy(), rec.acc.copy(), rec.mag.copy()
    gyr[k0:k1], acc[k0:k1], mag[k0:k1] = _corrupt(kind, gyr[k0:k1], acc[k0:k1], mag[k0:k1], cfg)
    runs = []
    for streams in ((rec.gyr, rec.acc, rec.mag), (gyr, acc, mag)):
        est = make_ours(cfg, engine).init(q=rec.q[0], h=rec.h)
        runs.append(run_started(est, rec.t, *streams)[0][:, :4])
    diff = metrics.error_angles(runs[1], runs[0])[0]
    n = int(round(WINDOW_S / rec.dt))
    rms_clean, rms_dist = (_running_rms(metrics.error_angles(q, rec.q)[0], n) for q in runs)
    outside = np.nonzero(rms_dist[k1:] > rms_clean[k1:] + WITHIN_DEG)[0]
    after = len(rec.t) - k1
    samples = 0 if len(outside) == 0 else (int(outside[-1]) + 1 if outside[-1] + 1 < after else None)
    return {"burst": kind, "burst_samples": k1 - k0, "samples_to_recover": samples,
            "seconds_to_recover": None if samples is None else samples * rec.dt,
            "max_diff_deg": float(diff.max()), "rms_before_deg": float(rms_clean[k0 - 1]),
            "schedule_time_s": float(est.signal("time")[0]), "run_s": float(rec.t[-1] - rec.t[0])}


def main():
    print(f"paper-sim, burst of {BURST_S:g} s at t = {AT_S:g} s; recovered: within {WITHIN_DEG:g}° of the clean run")
    for kind in BURSTS:
        r = recovery(kind)
        rec_s = "never" if r["samples_to_recover"] is None else f"{r['samples_to_recover']} samples ({r['seconds_to_recover']:.2f} s)"
        print(f"  {kind:<18} max difference {r['max_diff_deg']:8.3f}°, recovered after {rec_s}")


if __name__ == "__main__":
    main()
