"""The magnetometer's online hard-iron calibration (DESIGN §13, ``toolkit.calibration``):
the sphere fit against numpy's least squares, and the built-in model on the simulator
with a known offset."""

import math

import casadi as ca
import numpy as np
import pytest

from epahrs import preset
from epahrs.evaluation import metrics
from epahrs.evaluation.methods import make_ours
from epahrs.evaluation.simulator import Noise, simulate
from epahrs.models.default import lean_model
from epahrs.symbolic import quaternion as quat
from epahrs.toolkit import sphere_fit
from epahrs.toolkit.loader import CModel
from epahrs.toolkit.logs import run_started

#: The offset of the simulated magnetometer, half the field's norm.
OFFSET = 0.5 * np.array([0.6, -0.48, 0.64])


def _turning(seconds=90.0, offset=OFFSET, still=False):
    """A simulated turning motion (NED, dip 60°, 100 Hz) with a hard-iron offset; at rest
    with ``still``."""
    def omega(t):
        return np.zeros(3) if still else np.array([0.3 * math.sin(0.4 * t), 0.25 * math.cos(0.25 * t),
                                                     0.4 * math.sin(0.15 * t)])

    return simulate(omega, lambda t: np.zeros(3), seconds, 100.0, q0=quat.from_euler(0.2, -0.1, 0.5),
                    noise=Noise(bias0=(0.0, 0.0, 0.0)), mag_offset=offset, seed=1)


def test_the_sphere_fit_is_the_least_squares_sphere():
    """The fit of the moments (ridge 1e-12 of the norm²) equals the least-squares
    solution of ``|m|² = 2 mᵀo + c`` by numpy (measured 4.2e-12 of the norm), for readings
    that span only part of the sphere."""
    rng = np.random.default_rng(3)
    u = rng.normal(size=(500, 3)) * [1.0, 0.6, 0.2] + [0.3, 0.0, 0.9]
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    o, b = np.array([12.0, -30.0, 7.0]), 48.0
    m = o + b * u + 0.2 * rng.normal(size=u.shape)
    y = np.sum(m**2, axis=1)
    theta = np.linalg.lstsq(np.hstack([2 * m, np.ones((len(m), 1))]), y, rcond=None)[0]
    mu, cov = m.mean(axis=0), np.cov(m.T, bias=True)
    d = np.mean((m - mu) * (y - y.mean())[:, None], axis=0)
    upper = ca.DM([cov[0, 0], cov[0, 1], cov[0, 2], cov[1, 1], cov[1, 2], cov[2, 2]])
    fit, b2, trace, minors, det = (np.array(ca.DM(v)).ravel() for v in sphere_fit(
        ca.DM(mu), upper, float(y.mean()), ca.DM(d), ca.DM([1.0, 2.0, 3.0]), 1e-12 * b * b))
    eig = np.linalg.eigvalsh(cov)
    print(f"fit vs least squares: {np.abs(fit - theta[:3]).max() / b:.1e} of the norm")
    assert np.abs(fit - theta[:3]).max() <= 1e-10 * b
    assert float(b2[0]) == pytest.approx(theta[3] + theta[:3] @ theta[:3], rel=1e-9)
    # The invariants the excitation is read from: tr Σ, tr adj Σ, det Σ.
    assert [float(trace[0]), float(minors[0]), float(det[0])] == pytest.approx(
        [eig.sum(), eig[0] * eig[1] + eig[0] * eig[2] + eig[1] * eig[2], eig.prod()], rel=1e-6)


@pytest.mark.parametrize("every", [1, 10])
def test_the_simulator_offset_is_recovered(every):
    """An offset of half the field's norm, the default preset with the calibration on, the magnetometer at every
    sample or at every 10th: the offset within 2 % of the norm after 10.4 s and 10.6 s
    of turning and 0.21 %, 0.19 % at the end (90 s); the heading over the last 30 s
    0.080° and 0.039° RMS, against 4.7° with the calibration off."""
    rec = _turning()
    mags = rec.mag.copy()
    mags[np.arange(len(mags)) % every != 0] = np.nan
    out = {}
    for cal in (True, False):
        # reading_lag 0: the simulator's samples are instants
        est = make_ours(preset("default", frame="NED", mag_cal=cal, reading_lag=0.0), "c", "double")
        est.init(acc=rec.acc[0], mag=rec.mag[0])
        x, sig, outcome = run_started(est, rec.t, rec.gyr, rec.acc, mags, signals=("mag_offset",))
        assert not outcome.any()
        err = np.linalg.norm(sig["mag_offset"] - OFFSET, axis=1)
        _, _, head = metrics.error_angles(x[:, :4], rec.q)
        out[cal] = err, float(np.sqrt(np.mean(head[-3000:] ** 2)))
    err, head = out[True]
    converged = rec.t[np.nonzero(err > 0.02)[0][-1] + 1]
    print(f"every {every}: within 2 % from {converged:.1f} s, {err[-1]:.4f} at the end; heading {head:.3f}° "
          f"RMS (off: {out[False][1]:.2f}°)")
    assert converged <= 12.0 and err[-1] <= 0.004
    assert head <= 0.15 and out[False][1] >= 4.0


def test_at_rest_the_offset_is_not_estimated():
    """At rest the offset is unobservable: with the calibration on it stays zero, and
    the estimates are those of the lean build, which has no calibration (C, double;
    measured equal to the last bit)."""
    rec = _turning(20.0, still=True)
    est = make_ours(preset("default", frame="NED", mag_cal=True), "c", "double").init(acc=rec.acc[0], mag=rec.mag[0])
    x, sig, _ = run_started(est, rec.t, rec.gyr, rec.acc, rec.mag, signals=("mag_offset",))
    lean = CModel(lean_model, "double", {"frame": "NED"}).init(acc=rec.acc[0], mag=rec.mag[0])
    x_lean, _, _ = run_started(lean, rec.t, rec.gyr, rec.acc, rec.mag)
    assert not np.any(sig["mag_offset"])
    assert np.abs(x - x_lean).max() == 0.0

