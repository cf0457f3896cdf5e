"""The smoother (``engines.smoother``, DESIGN §14): its Gauss-Newton solution against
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
from epahrs.evaluation import metrics
from epahrs.data.simulator import Noise, simulate
from epahrs.models.default import model, params_of
from epahrs.symbolic import quaternion as quat
from epahrs.engines.estimator import forward_pass, smooth_started
from epahrs.engines.runs import make_estimator, run_started
from epahrs.toolkit.model import ModelError
from epahrs.engines.smoother import (Smoother, extended, extended_problem, ipopt_reference, smooth_pass,
                                     tridiagonal_solve)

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
    measured 2.5e-14 (built-in) and 1.4e-13 (Huber), bound 1e-11 (the solver stopped at 1e-6
    is 4e-10 to 1e-8 off). A model file smooths with no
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
    assert worst <= 1e-11


def _velocity_problem(rec, n):
    """The built-in's smoothing model (with the velocity) on ``n`` samples of ``rec``:
    the forward pass of the built-in, its smoother's solution, and the extended
    problem (the velocity started at zero, the arrival cost on ``q`` and ``a``)."""
    est = make_estimator(model, "c", params={**params_of(preset("default", frame="ENU")), "frame": "ENU"})
    est.init(acc=rec.acc[0], mag=rec.mag[0])
    sensors = (rec.t[:n], rec.gyr[:n], rec.acc[:n], rec.mag[:n])
    x, signals, outcome = forward_pass(est, *sensors)
    stacked = np.column_stack([signals[g.name] for g in model.signals])
    base = Smoother(model, vector=est.params)
    xs = base.solve(base.problem(*sensors, x, stacked, est.h, outcome), x, tol=1e-12, max_iter=50)[0]
    smoother, prob = extended_problem(model, est.params, sensors, x, stacked, est.h, outcome)
    assert smoother.arrival == ["q", "acceleration"]  # the velocity's start is not the filter's
    return est, sensors, (x, stacked, outcome), xs, smoother, prob


def test_the_block_tridiagonal_solve_is_numpys_dense_solve():
    """``tridiagonal_solve`` (the block Cholesky in C the Gauss-Newton solves with)
    against ``numpy.linalg.solve`` of the same matrix written out dense: 50 blocks of
    9, a random positive definite block-tridiagonal matrix, measured 5e-16 relative;
    and a block that is not positive definite is named."""
    rng = np.random.default_rng(4)
    N, n = 50, 9
    H = np.zeros((N * n, N * n))
    for k in range(N):  # random blocks on the three block diagonals, made diagonally dominant
        A = rng.normal(size=(n, n))
        H[k * n:(k + 1) * n, k * n:(k + 1) * n] = A @ A.T + 4 * n * np.eye(n)
        if k + 1 < N:
            B = rng.normal(size=(n, n))
            H[k * n:(k + 1) * n, (k + 1) * n:(k + 2) * n] = B
            H[(k + 1) * n:(k + 2) * n, k * n:(k + 1) * n] = B.T
    b = rng.normal(size=(N, n))
    D = np.array([H[k * n:(k + 1) * n, k * n:(k + 1) * n].ravel(order="F") for k in range(N)])
    O = np.array([H[k * n:(k + 1) * n, (k + 1) * n:(k + 2) * n].ravel(order="F") for k in range(N - 1)])
    mine = tridiagonal_solve(D, O, b)
    ref = np.linalg.solve(H, b.ravel()).reshape(N, n)
    rel = np.abs(mine - ref).max() / np.abs(ref).max()
    print(f"block tridiagonal against dense: {rel:.1e}")
    assert rel <= 1e-13
    D[7, 0] = -1.0
    with pytest.raises(np.linalg.LinAlgError, match="sample 7"):
        tridiagonal_solve(D, O, b)


def test_the_velocity_smoother_is_ipopt():
    """The built-in's smoothing model (``make(velocity=True)``, ``model.smoothing``) on
    300 samples, from the built-in's smoothed solution with the velocity at zero:
    :func:`extended`'s solution against IPOPT's on the same problem (the arrival cost on
    ``q`` and ``a`` only), measured 1.6e-14 (bound 1e-11: the solver stopped at 1e-6 is 4e-10 to 1e-8 off)."""
    rec = _recording(3.0)
    est, sensors, (x, stacked, outcome), xs, smoother, prob = _velocity_problem(rec, 300)
    mine = extended(model, est.params, sensors, x, stacked, est.h, outcome, xs, tol=1e-12, max_iter=50)
    ref = ipopt_reference(smoother, prob, np.hstack([xs, np.zeros((300, 3))]))[:, :7]
    worst = np.abs(mine - _same_sign(mine, ref, slice(0, 4))).max()
    print(f"velocity smoother against IPOPT {worst:.1e}")
    assert worst <= 1e-11


def test_the_velocity_lowers_the_smoothed_inclination_on_the_simulator():
    """60 s of turning and accelerating (a bounded velocity), the default preset: the
    smoother with the velocity (``smooth_pass``) against the built-in's own smoother,
    inclination RMS after 5 s: measured 0.310° → 0.285° (0.92×; bound 0.95×)."""
    rec = _recording(60.0, seed=3)
    est, sensors, (x, stacked, outcome), xs, smoother, prob = _velocity_problem(rec, len(rec.t))
    signals = {g.name: stacked[:, sl] for g, sl in zip(model.signals, model.slices("signals").values())}
    with_velocity = smooth_pass(model, est.params, *sensors, x, signals, est.h, outcome)
    k = int(5 * RATE)

    def inclination(q):
        return float(np.sqrt(np.mean(np.square(metrics.error_angles(q[k:, :4], rec.q[k:])[1]))))

    own, velocity = inclination(xs), inclination(with_velocity)
    print(f"inclination: own smoother {own:.3f}°, with the velocity {velocity:.3f}°")
    assert velocity <= 0.95 * own


def test_a_smoothing_model_must_extend_the_model():
    """``model.smoothing(..., model=f)``: a model whose blocks do not begin with this
    one's is refused when the smoother asks for it, naming both."""
    from epahrs.models.default import make

    m = make("plain")[0]
    m.smoothing(m.smoothing_params, model=lambda: make("other", calibrate=False)[0])
    with pytest.raises(ModelError, match="does not extend 'plain'"):
        m.smoothing_model()


def test_the_smoother_beats_the_filter_on_the_simulator():
    """60 s of turning and accelerating with sensor noise (no bias), the default preset:
    the filter's attitude errs by 0.841° RMS after 5 s, the smoother's by 0.327°
    (measured, 0.39×; 0.310° without the velocity); the bound is 0.45 × the filter's."""
    rec = _recording(60.0, seed=3)
    est = make_estimator(model, "c", params={**params_of(preset("default", frame="ENU")), "frame": "ENU"})
    est.init(acc=rec.acc[0], mag=rec.mag[0])
    xs, _, _, x = smooth_started(est, rec.t, rec.gyr, rec.acc, rec.mag)

    def rms(qs):
        err = metrics.error_angles(qs[int(5 * RATE):], rec.q[int(5 * RATE):])[0]
        return float(np.sqrt(np.mean(np.square(err))))

    filt, smooth = rms(x[:, :4]), rms(xs[:, :4])
    print(f"filter {filt:.3f}°, smoother {smooth:.3f}°")
    assert smooth <= 0.45 * filt, (filt, smooth)


def test_an_uncalibrated_magnetometer_is_smoothed_from_the_first_sample():
    """A hard-iron offset of half the field's norm, the sensor still for 10 s and then
    turning (60 s, 100 Hz, the default preset with the calibration on): the filter's heading keeps the
    uncalibrated start's error until the offset is seen; the smoother's second forward
    pass starts from the fit's last moments, re-aligns as it re-reads the first sample,
    and its smoothed attitude is right from the start. RMS over the whole log, measured:
    filter 25.20°, smoother 0.48° (its second forward pass 0.38°)."""
    def omega(t):
        return np.zeros(3) if t < 10.0 else _turning(t)

    rec = simulate(omega, lambda t: np.zeros(3), 60.0, RATE, q0=quat.from_euler(0.2, -0.1, 0.5),
                   noise=Noise(bias0=(0, 0, 0), bias_drive=0), frame="ENU", mag_offset=0.5 * np.array([0.6, -0.48, 0.64]),
                   seed=2)
    params = {**params_of(preset("default", frame="ENU", mag_cal=True)), "frame": "ENU"}
    est = make_estimator(model, "c", params=params)
    est.init(acc=rec.acc[0], mag=rec.mag[0])
    xs, _, _, x = smooth_started(est, rec.t, rec.gyr, rec.acc, rec.mag)
    filt = make_estimator(model, "c", params=params)
    filt.init(acc=rec.acc[0], mag=rec.mag[0])
    xf = run_started(filt, rec.t, rec.gyr, rec.acc, rec.mag)[0]

    def rms(qs):
        err = metrics.error_angles(qs, rec.q)[0]
        return float(np.sqrt(np.mean(np.square(err))))

    print(f"filter {rms(xf[:, :4]):.2f}°, smoother {rms(xs[:, :4]):.2f}°, its forward pass {rms(x[:, :4]):.2f}°")
    assert rms(xf[:, :4]) >= 10.0  # the case: the filter cannot know the offset at the start
    assert rms(xs[:, :4]) <= 0.6


def test_estimator_smooth_is_ipopt_on_the_whole_problem():
    """``Estimator.smooth`` (its Python forward passes, the smoother, the velocity
    model) against IPOPT on the problem it ends with, built from the C engine's forward
    passes (the velocity model's whole log, the arrival cost on ``q`` and ``a``): measured
    1.8e-11 (the smoother stops at 1e-9; bound 1e-10, which the smoother stopped at 1e-6
    or a different problem exceeds)."""
    rec, n = _recording(3.0), 200
    sensors = (rec.t[:n], rec.gyr[:n], rec.acc[:n], rec.mag[:n])
    py = Estimator(preset("default", frame="ENU")).init(acc=rec.acc[0], mag=rec.mag[0])
    run = py.smooth(*sensors)
    c = make_estimator(model, "c", params={**params_of(preset("default", frame="ENU")), "frame": "ENU"})
    c.init(acc=rec.acc[0], mag=rec.mag[0])
    x, signals, outcome = forward_pass(c, *sensors)
    stacked = np.column_stack([signals[g.name] for g in model.signals])
    smoother, prob = extended_problem(model, c.params, sensors, x, stacked, c.h, outcome)
    ref = ipopt_reference(smoother, prob, np.hstack([x, np.zeros((n, 3))]))[:, :7]
    worst = np.abs(run.x - _same_sign(run.x, ref, slice(0, 4))).max()
    print(f"Estimator.smooth against IPOPT {worst:.1e}")
    assert worst <= 1e-10
    assert run["linear"].shape == (200, 3) and run["bias"].shape == (200, 3)


def test_a_one_sample_log_smooths_to_its_start():
    """One sample: no sample links anything, so the smoother's velocity (which only the
    samples after the first determine) is left out and the estimate is the start
    (it was refused as a singular system)."""
    rec = _recording(1.0)
    est = Estimator(preset("default", frame="ENU")).init(acc=rec.acc[0], mag=rec.mag[0])
    start = est.estimate
    run = est.smooth(rec.t[:1], rec.gyr[:1], rec.acc[:1], rec.mag[:1])
    assert run.x.shape == (1, 7) and np.abs(run.x[0] - start).max() <= 1e-15


def test_the_window_is_the_whole_log_at_its_length_and_each_window_is_ipopts():
    """The moving horizon (``Smoother.solve_windows``): a window of the log's length
    is the whole-log solution (the same call); with 120 samples each window's problem
    (the filter's estimate as its arrival cost) solved, and the last window's estimates
    against IPOPT's on that window: measured 4.6e-14 (bound 1e-11: the solver stopped at 1e-6 is 4e-10 to 1e-8 off)."""
    rec = _recording(3.0)
    smoother, prob, x = _problem(model, {**params_of(preset("default", frame="ENU")), "frame": "ENU"}, rec, 300)
    whole = smoother.solve(prob, x, tol=1e-12, max_iter=50)[0]
    assert np.array_equal(smoother.solve_windows(prob, x, 300, tol=1e-12, max_iter=50), whole)
    moving = smoother.solve_windows(prob, x, 120, tol=1e-12, max_iter=50)
    last = smoother.window(prob, x, 180, 299)
    ref = ipopt_reference(smoother, last, x[180:300])
    worst = np.abs(moving[270:] - _same_sign(moving[270:], ref[90:], slice(0, 4))).max()
    print(f"window: the last 30 samples against IPOPT {worst:.1e}")
    assert worst <= 1e-11
    assert np.abs(moving - whole).max() > 1e-6  # a window sees less than the whole log
