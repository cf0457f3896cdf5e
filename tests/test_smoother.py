"""The smoother (``toolkit.smoother``, DESIGN §14): its Gauss-Newton solution against
IPOPT on the same whole-log problem, for the built-in model and for a toolkit model
file with a robust loss (no declaration of its own); and on the simulator, with known
truth, it beats the filter."""

import importlib.util
import math
import os

import numpy as np
import pytest

from epahrs import Estimator
from epahrs.config import preset
from epahrs.evaluation.simulator import Noise, simulate
from epahrs.models.default import model, params_of
from epahrs.symbolic import quaternion as quat
from epahrs.toolkit.logs import make_estimator, run_started, smooth_started
from epahrs.toolkit.smoother import Smoother, ipopt_reference

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RATE = 100.0


def _turning(t):
    return np.array([0.6 * math.sin(0.9 * t), 0.4 * math.cos(0.7 * t), 0.8 * math.sin(0.3 * t)])


def _accelerating(t):
    return np.array([1.0 * math.sin(2.0 * t), 0.6 * math.cos(1.3 * t), 0.4 * math.sin(3.1 * t)])


def _recording(seconds, seed=0):
    return simulate(_turning, _accelerating, seconds, RATE, noise=Noise(bias0=(0, 0, 0), bias_drive=0), frame="ENU",
                    seed=seed)


def _example(name):
    spec = importlib.util.spec_from_file_location(name, os.path.join(ROOT, "examples", f"{name}.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.model


def _problem(m, params, rec, n):
    est = make_estimator(m, "python", params=params)
    est.init(acc=rec.acc[0], mag=rec.mag[0])
    names = [g.name for g in m.signals]
    x, signals, outcome = run_started(est, rec.t[:n], rec.gyr[:n], rec.acc[:n], rec.mag[:n], signals=names)
    stacked = np.column_stack([signals[k] for k in names]) if names else np.zeros((n, 0))
    smoother = Smoother(m, vector=est.params)
    return smoother, smoother.problem(rec.t[:n], rec.gyr[:n], rec.acc[:n], rec.mag[:n], x, stacked, est.h, outcome), x


def _same_sign(x, ref, q):
    """``ref`` with each quaternion's sign that of ``x``'s."""
    ref = ref.copy()
    flip = np.sum(x[:, q] * ref[:, q], axis=1) < 0
    ref[flip, q] *= -1
    return ref


@pytest.mark.parametrize("which", ["builtin", "huber_accelerometer"])
def test_gauss_newton_is_ipopt_on_a_short_log(which):
    """300 samples of a turning, accelerating motion: the banded Gauss-Newton solution
    (IRLS for the Huber loss) against IPOPT's on the same problem, every state component:
    measured 2.5e-14 (built-in) and 1.4e-13 (Huber). A model file smooths with no
    declaration of its own."""
    rec = _recording(3.0)
    if which == "builtin":
        m, params = model, {**params_of(preset("default", frame="ENU")), "frame": "ENU"}
    else:
        m, params = _example(which), {"frame": "ENU"}
    smoother, prob, x = _problem(m, params, rec, 300)
    xs, iterations, _ = smoother.solve(prob, x, tol=1e-12, max_iter=50)
    assert iterations < 50
    ref = ipopt_reference(smoother, prob, x)
    q = m.slices()[m.quaternion_block.name]
    worst = np.abs(xs - _same_sign(xs, ref, q)).max()
    print(f"{which}: Gauss-Newton against IPOPT {worst:.1e}")
    assert worst <= 1e-8


def test_the_smoother_beats_the_filter_on_the_simulator():
    """60 s of turning and accelerating with sensor noise (no bias), the default preset:
    the filter's attitude errs by 0.827° RMS after 5 s, the smoother's by 0.310°
    (measured, 0.37×); the bound is 0.45 × the filter's."""
    rec = _recording(60.0, seed=3)
    est = make_estimator(model, "c", params={**params_of(preset("default", frame="ENU")), "frame": "ENU"})
    est.init(acc=rec.acc[0], mag=rec.mag[0])
    xs, _, _, x = smooth_started(est, rec.t, rec.gyr, rec.acc, rec.mag)

    def rms(qs):
        err = [quat.angle(quat.error(a, b)) for a, b in zip(qs[int(5 * RATE):], rec.q[int(5 * RATE):])]
        return math.degrees(float(np.sqrt(np.mean(np.square(err)))))

    filt, smooth = rms(x[:, :4]), rms(xs[:, :4])
    print(f"filter {filt:.3f}°, smoother {smooth:.3f}°")
    assert smooth <= 0.45 * filt, (filt, smooth)


def test_an_uncalibrated_magnetometer_is_smoothed_from_the_first_sample():
    """A hard-iron offset of half the field's norm, the sensor still for 10 s and then
    turning (60 s, 100 Hz, the default preset): the filter's heading keeps the
    uncalibrated start's error until the offset is seen; the smoother's second forward
    pass starts from the fit's last moments, re-aligns as it re-reads the first sample,
    and its smoothed attitude is right from the start. RMS over the whole log, measured:
    filter 25.20°, smoother 0.47° (its second forward pass 0.38°)."""
    def omega(t):
        return np.zeros(3) if t < 10.0 else _turning(t)

    rec = simulate(omega, lambda t: np.zeros(3), 60.0, RATE, q0=quat.from_euler(0.2, -0.1, 0.5),
                   noise=Noise(bias0=(0, 0, 0), bias_drive=0), frame="ENU", mag_offset=0.5 * np.array([0.6, -0.48, 0.64]),
                   seed=2)
    est = make_estimator(model, "c", params={**params_of(preset("default", frame="ENU")), "frame": "ENU"})
    est.init(acc=rec.acc[0], mag=rec.mag[0])
    xs, _, _, x = smooth_started(est, rec.t, rec.gyr, rec.acc, rec.mag)
    filt = make_estimator(model, "c", params={**params_of(preset("default", frame="ENU")), "frame": "ENU"})
    filt.init(acc=rec.acc[0], mag=rec.mag[0])
    xf = run_started(filt, rec.t, rec.gyr, rec.acc, rec.mag)[0]

    def rms(qs):
        err = [quat.angle(quat.error(a, b)) for a, b in zip(qs, rec.q)]
        return math.degrees(float(np.sqrt(np.mean(np.square(err)))))

    print(f"filter {rms(xf[:, :4]):.2f}°, smoother {rms(xs[:, :4]):.2f}°, its forward pass {rms(x[:, :4]):.2f}°")
    assert rms(xf[:, :4]) >= 10.0  # the case: the filter cannot know the offset at the start
    assert rms(xs[:, :4]) <= 0.6


def test_estimator_smooth_is_the_c_engine_smoothed():
    """``Estimator.smooth`` (its Python forward pass) and the smoother from the C
    engine's forward pass: the same smoothed estimates, each converged to 1e-9
    (measured 6.8e-10)."""
    rec = _recording(3.0)
    py = Estimator(preset("default", frame="ENU")).init(acc=rec.acc[0], mag=rec.mag[0])
    run = py.smooth(rec.t[:200], rec.gyr[:200], rec.acc[:200], rec.mag[:200])
    c = make_estimator(model, "c", params={**params_of(preset("default", frame="ENU")), "frame": "ENU"})
    c.init(acc=rec.acc[0], mag=rec.mag[0])
    xs = smooth_started(c, rec.t[:200], rec.gyr[:200], rec.acc[:200], rec.mag[:200])[0]
    assert np.abs(run.x - xs).max() <= 5e-9
    assert run["linear"].shape == (200, 3) and run["bias"].shape == (200, 3)


def test_the_window_is_the_whole_log_at_its_length_and_each_window_is_ipopts():
    """The moving horizon (``Smoother.solve_windows``): a window of the log's length
    is the whole-log solution (the same call); with 120 samples each window's problem
    (the filter's estimate as its arrival cost) solved, and the last window's estimates
    against IPOPT's on that window: measured 4.6e-14 (bound 1e-8)."""
    rec = _recording(3.0)
    smoother, prob, x = _problem(model, {**params_of(preset("default", frame="ENU")), "frame": "ENU"}, rec, 300)
    whole = smoother.solve(prob, x, tol=1e-12, max_iter=50)[0]
    assert np.array_equal(smoother.solve_windows(prob, x, 300, tol=1e-12, max_iter=50), whole)
    moving = smoother.solve_windows(prob, x, 120, tol=1e-12, max_iter=50)
    last = smoother.window(prob, x, 180, 299)
    ref = ipopt_reference(smoother, last, x[180:300])
    worst = np.abs(moving[270:] - _same_sign(moving[270:], ref[90:], slice(0, 4))).max()
    print(f"window: the last 30 samples against IPOPT {worst:.1e}")
    assert worst <= 1e-8
    assert np.abs(moving - whole).max() > 1e-6  # a window sees less than the whole log
