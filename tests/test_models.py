"""The built-in estimator as a toolkit model (``epahrs/models/default.py``): signals,
a registered step and the staged kernels, held against the built-in Python estimator
(``tests/reference``, its formulation written out by hand) and against the generic step; its C is
``generated_c/`` (its cost budgets: ``test_perf.py``)."""

import math
import os
import shutil

import casadi as ca
import numpy as np
import pytest

from epahrs.codegen.build import c_compiler_available
from epahrs.config import preset as config_preset
from epahrs.evaluation.bench import run_ours
from epahrs.data.readers import broad_trials, read_broad
from epahrs.evaluation.methods import make_ours
from epahrs.models.default import make, model, paper_model, preset
from epahrs.engines import ModelEstimator
from epahrs.toolkit import Model, ModelError, rotate_to_body, time_weight
from epahrs.toolkit.derive import _random_point
from epahrs.engines.runs import run_started
from reference.estimator import Estimator as Reference

BROAD = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "..", "shared", "data", "broad")
needs_cc = pytest.mark.skipif(not c_compiler_available(), reason="needs a C compiler")
needs_broad = pytest.mark.skipif(not os.path.isdir(BROAD), reason="needs ../shared/data/broad")


def _trials():
    return [read_broad(path) for path in broad_trials(BROAD)]


#: The reference takes the accelerometer and magnetometer as instants: the model is held
#: against it with ``reading_lag`` 0 (the turn of the readings: ``test_acceleration.py``).
AS_REFERENCE = {"reading_lag": 0.0}


def _params(name, log):
    return {**preset(name), "frame": log.frame, **AS_REFERENCE}


def _python_runs(est_a, est_b, log, n):
    """The largest difference of two Python estimators' estimates over ``n`` samples."""
    worst = 0.0
    for est in (est_a, est_b):
        est.init(acc=log.acc[0], mag=log.mag[0])
    for k in range(1, n):
        dt = log.t[k] - log.t[k - 1]
        worst = max(worst, float(np.abs(est_a.update(log.gyr[k], log.acc[k], log.mag[k], dt)
                                        - est_b.update(log.gyr[k], log.acc[k], log.mag[k], dt)).max()))
    return worst


@needs_broad
@pytest.mark.parametrize("name,prediction", [("default", "gyro"), ("paper", "spline"), ("paper", "gyro+spline")])
def test_the_model_in_python_is_the_builtin_estimator(name, prediction):
    """The model file's Python estimator against the reference (``tests/reference``, its own
    kernels), the same prediction, sample and parameters: the default model, and the
    spline's predictions in the joint model (``paper_model``, the only one with the
    spline's history): measured 3.6e-15 (default, gyro), 1.4e-14 (paper, spline) and
    1.2e-14 (paper, gyro+spline)."""
    log = _trials()[0]
    cfg = config_preset(name, frame=log.frame, prediction=prediction)
    ours = ModelEstimator(model if name == "default" else paper_model, "embedded",
                          {**_params(name, log), "prediction": prediction} if name == "paper" else _params(name, log))
    worst = _python_runs(Reference(cfg, solver="embedded"), ours, log, 1500)
    print(f"{name}, {prediction}: {worst:.1e}")
    assert worst <= 1e-11
    assert np.abs(ours.signal("bias") - 0).max() < 1.0  # the signal getter reads a value, in rad/s


@needs_cc
@needs_broad
@pytest.mark.parametrize("name", ["default", "scenarios", "paper"])
def test_the_model_c_is_the_builtin_estimator_on_broad(name):
    """The model's C (``generated_c/``) against the reference (``tests/reference``, the built-in's own
    kernels, ``symbolic.dynamics``, in Python), each preset, the first 1,000 samples of
    each of the 8 BROAD trials (3.5 s, the start-up schedule's whole ramp; a formula
    that differs shows at the first samples): measured 1.5e-15 (default), 9.0e-16
    (scenarios) and 2.9e-16 (paper) per state component."""
    worst = 0.0
    for log in _trials():
        n = 1000
        c = make_ours(config_preset(name, frame=log.frame, **AS_REFERENCE)).init(acc=log.acc[0], mag=log.mag[0])
        x, _, outcome = c.run_log(log.t[:n], log.gyr[:n], log.acc[:n], log.mag[:n])
        assert not outcome.any()
        ref, _, _ = run_started(Reference(config_preset(name, frame=log.frame), solver="embedded")
                                .init(acc=log.acc[0], mag=log.mag[0]), log.t[:n], log.gyr[:n], log.acc[:n], log.mag[:n])
        worst = max(worst, float(np.abs(ref - x).max()))
    assert worst <= 1e-12


@needs_cc
@needs_broad
def test_the_float_c_is_the_double_c_on_broad():
    """The float build against the double build, the 8 BROAD trials whole, the default
    preset: measured 5.5e-6 per quaternion component (bound 1e-5), and per acceleration
    component 3.8e-6 to 1.28e-5 of the trial's largest acceleration (bound 3e-5 of it:
    float's 6e-8 carried over a trial; trial 25's taps reach 289 m/s², 1.47e-3 m/s² apart,
    5.1e-6 of it)."""
    worst_q = worst_a = 0.0
    for log in _trials():
        x = {real: run_ours(log, config_preset("default", frame=log.frame), "c", real)[0] for real in ("double", "float")}
        diff = np.abs(x["double"] - x["float"])
        worst_q = max(worst_q, float(diff[:, :4].max()))
        worst_a = max(worst_a, float(diff[:, 4:].max() / np.abs(x["double"][:, 4:]).max()))
    print(f"float vs double: q {worst_q:.1e}, a {worst_a:.1e} of the trial's largest")
    assert worst_q <= 1e-5 and worst_a <= 3e-5


def test_the_registered_step_is_the_generic_step():
    """The closed form each built-in model registers against the toolkit's AD
    Gauss-Newton step of the same terms, at 50 random points each: the acceleration
    apart (``model``) and jointly with the tilt (``paper_model``): measured 6e-15."""
    rng = np.random.default_rng(1)
    worst = 0.0
    generic = make("no_closed_form", closed_form=False)[0].build()  # epahrs generate --step generic
    assert generic["step"] is generic["generic_step"]
    for m in (model, paper_model):
        built = m.build()
        assert built["step"] is not built["generic_step"]
        for _ in range(50):
            x, s, gyr, acc, mag, mag_ok, dt, h = _random_point(m, built, rng)
            xhat = x + 0.01 * rng.normal(size=7)
            xhat[:4] /= np.linalg.norm(xhat[:4])
            w = np.abs(rng.normal(size=5))
            w[3] = 1  # the attitude prior's weight
            args = dict(x=x, xhat=xhat, x_prev=x, s_prev=s, s=s, gyr=gyr, acc=acc, mag=mag, mag_ok=mag_ok, dt=dt,
                        h=h, p=m.defaults(), w=w)
            one, two = built["step"](**args), built["generic_step"](**args)
            worst = max(worst, float(np.abs(np.array(one["x_next"]) - np.array(two["x_next"])).max()),
                        abs(float(one["step2"]) - float(two["step2"])))
    assert worst <= 1e-12


@needs_broad
def test_extending_the_builtin_by_a_term_of_weight_zero_changes_nothing():
    """``make()`` plus a term of weight zero: the registered step is left (a term was
    added), the generic step takes its place, and the estimates are the built-in
    model's: measured 4.7e-16 over 2,000 samples."""
    extended, parts = make("plus_zero")
    extended.term("zero", parts.a.x / parts.g0, weight=0.0)
    built = extended.build()
    assert built["step"] is built["generic_step"]
    log = _trials()[0]
    worst = _python_runs(ModelEstimator(model, "embedded", _params("default", log)),
                         ModelEstimator(extended, "embedded", _params("default", log)), log, 2000)
    assert worst <= 1e-12


def test_signals_are_checked_by_name():
    """A rule that reads a signal declared after it, a term that reads a signal the
    solve writes, and a wrong shape are refused, naming the signal."""
    def base():
        m = Model("sig")
        q = m.quaternion("q")
        m.term("acc", rotate_to_body(q.x, -m.gravity) / m.g0 - m.acc / m.g0, weight=time_weight(m.dt, 1.0))
        m.term("prior", q.hat - q.x)
        return m, q

    for size in (1, 3):  # a later vector signal too (the message names its elements)
        m, q = base()
        first, second = m.signal("first", size), m.signal("second", size)
        m.update(first, second.now + 1)
        with pytest.raises(ModelError, match="signal 'first'.*now of signals declared before it"):
            m.build()
    m, q = base()
    after = m.signal("after", 4)
    m.update(after, q.x)  # reads the solution: runs after the solve
    m.term("reads_after", after.now - q.x)
    with pytest.raises(ModelError, match="term 'reads_after'.*after_now"):
        m.build()
    m, q = base()
    with pytest.raises(ModelError, match="signal 'wide'.*rule has shape"):
        m.update(m.signal("wide", 2), ca.SX.zeros(3))
        m.build()


@needs_cc
def test_a_signal_reaches_c_and_python():
    """A low-pass of the accelerometer as a signal, read by the accelerometer term:
    its C getter and its Python value agree, and it follows its rule."""
    from epahrs.engines.clib import CModel

    m = Model("lowpass_acc")
    q = m.quaternion("q")
    tau = m.parameter("tau_lp", 0.1, "s", lo=0, hi=math.inf, lo_open=True, doc="low-pass time constant")
    lp = m.signal("acc_lp", 3, init=m.acc, unit="m/s^2")
    alpha = 1 - ca.exp(-m.dt / tau)
    m.update(lp, lp.prev + alpha * (m.acc - lp.prev))
    m.term("acc", (rotate_to_body(q.x, -m.gravity) - lp.now) / m.g0, weight=time_weight(m.dt, 1.0))
    m.term("prior", q.hat - q.x)
    acc0, mag = np.array([0.0, 0.0, 9.81]), np.array([0.3, 0.0, -0.4])
    c, py = CModel(m, "double"), ModelEstimator(m, "embedded")
    for est in (c, py):
        est.init(acc=acc0, mag=mag)
        for _ in range(10):
            est.update([0.0, 0.0, 0.0], [1.0, 0.0, 9.81], mag, 0.01)
    expected = acc0 + (np.array([1.0, 0.0, 9.81]) - acc0) * (1 - math.exp(-10 * 0.01 / 0.1))  # e^(-t/tau) left
    assert np.abs(py.signal("acc_lp") - expected).max() <= 1e-12
    assert np.abs(c.signal("acc_lp") - py.signal("acc_lp")).max() <= 1e-14


@needs_cc
@needs_broad
def test_the_example_that_extends_the_builtin_scores_as_the_builtin():
    """``examples/default_with_mag_offset.py`` (the built-in plus a magnetometer offset
    block and its term, beside the built-in's own online calibration, off in the default
    preset) on the 8 BROAD trials: the mean total error within 1 % of the built-in's
    (measured 2.2283° against 2.2249°, +0.16 %; +0.62 % with the calibration on; the issue
    asks for 2 %)."""
    from epahrs.evaluation.bench import model_quaternions, score
    from epahrs.toolkit.files import load_model

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    extended = load_model(os.path.join(root, "examples", "default_with_mag_offset.py") + ":model")
    ours, theirs = [], []
    for log in _trials():
        ours.append(score(log, model_quaternions(extended, log, "c", params={"frame": log.frame}))["total_rmse_deg"])
        theirs.append(score(log, run_ours(log, config_preset("default", frame=log.frame))[0][:, :4])["total_rmse_deg"])
    assert np.mean(ours) <= 1.01 * np.mean(theirs)


@needs_cc
@needs_broad
def test_the_model_bridges_as_the_builtin():
    """BROAD trial 02 (3,000 samples) with the accelerometer NaN at every 10th sample
    and a NaN gyro sample (which cannot be bridged): the model's C bridges and skips
    the same samples as the reference Python estimator, with the same estimates
    (measured 2.2e-16), and the model's Python ``propagate`` is its C's. The heading
    term is off (``tau_mag`` inf): over a bridged sample the model's heading weight
    accumulates the time passed (``head_w``, DESIGN §13), the reference's does not."""
    log = _trials()[0]
    n = 3000
    acc = log.acc[:n].copy()
    acc[np.arange(n) % 10 == 5] = np.nan
    gyr = log.gyr[:n].copy()
    gyr[1234] = np.nan
    cfg = config_preset("default", frame=log.frame, tau_mag=math.inf, **AS_REFERENCE)
    ref_x, _, ref_outcome = run_started(Reference(cfg, solver="embedded").init(acc=acc[0], mag=log.mag[0]),
                                        log.t[:n], gyr, acc, log.mag[:n])
    est = make_ours(cfg).init(acc=acc[0], mag=log.mag[0])
    x, _, outcome = est.run_log(log.t[:n], gyr, acc, log.mag[:n])
    assert np.array_equal(outcome, ref_outcome)
    assert np.flatnonzero(outcome == 2).tolist() == [1234]
    assert (outcome == 1).sum() == np.sum(np.arange(1, n) % 10 == 5)
    assert np.abs(x - ref_x).max() <= 1e-12
    py = ModelEstimator(model, "embedded", {**_params("default", log), "tau_mag": math.inf}).init(acc=acc[0],
                                                                                                 mag=log.mag[0])
    for k in range(1, 30):
        dt = log.t[k] - log.t[k - 1]
        step = py.update(log.gyr[k], acc[k], log.mag[k], dt) if k % 10 != 5 else py.propagate(log.gyr[k], dt)
        assert np.abs(step - x[k]).max() <= 1e-14


@needs_cc
def test_the_presets_are_the_models_parameter_sets_in_c_and_python():
    """``epahrs_config_scenarios`` of the model's C and ``epahrs_paper_config_paper`` of
    the paper's model set every field to ``epahrs.config``'s preset, as
    ``model.presets`` does in Python."""
    import ctypes

    from epahrs.engines.clib import CModel

    for m, name in ((model, "scenarios"), (paper_model, "paper")):
        c = CModel(m, "double")
        fn = c._fn(f"config_{name}")
        fn.argtypes, fn.restype = [ctypes.POINTER(type(c.c_config))], None
        cfg = type(c.c_config)()
        fn(ctypes.byref(cfg))
        expected = m.param_vector(m.presets[name])
        assert [getattr(cfg, par.name) for par in m.parameters] == pytest.approx(list(expected), rel=0, abs=0)
        cfg_py = config_preset(name)
        assert all(m.presets[name][par.name] == getattr(cfg_py, par.name) for par in m.parameters)


@needs_cc
@needs_broad
def test_init_attitude_is_the_builtins():
    """Started at a given attitude and field (``epahrs_init_attitude``: every other
    block at its init, the signals at their start), the model's C and Python run as the
    built-in Python estimator started alike, 2,000 samples of BROAD trial 02 (measured
    8.6e-15)."""
    from epahrs.engines.clib import CModel

    log = _trials()[0]
    q0, h0 = np.array([0.9, 0.1, -0.2, 0.3]), np.array([0.0, 0.5, -0.8])
    ref = Reference(config_preset("default", frame=log.frame), solver="embedded").init(q=q0, h=h0)
    c = CModel(model, "double", _params("default", log)).init(q=q0, h=h0)
    py = ModelEstimator(model, "embedded", _params("default", log)).init(q=q0, h=h0)
    assert np.abs(c.signal("bias")).max() == 0 and c.signal("mag_norm")[0] == 0
    worst = 0.0
    for k in range(1, 2000):
        dt = log.t[k] - log.t[k - 1]
        args = (log.gyr[k], log.acc[k], log.mag[k], dt)
        x_ref = ref.update(*args)
        worst = max(worst, float(np.abs(c.update(*args) - x_ref).max()))
        if k < 200:
            assert np.abs(py.update(*args) - x_ref).max() <= 1e-12
    assert worst <= 1e-12


@pytest.mark.skipif(not shutil.which("cc"), reason="needs a C compiler")
@pytest.mark.parametrize("real", ["double", "float"])
def test_the_fuzz_harness_runs_on_a_models_library(tmp_path, real):
    """The built-in library's fuzz harness, generated for a model (its presets, its
    config fields, its state's blocks and signals), under ASan/UBSan: the built-in
    model and ``bias_state`` (no signals). A rejected call leaves the state byte for
    byte; an accepted one leaves it finite with a unit quaternion."""
    from epahrs.evaluation import robustness
    from epahrs.codegen.generate import generate
    from epahrs.toolkit.files import load_model

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    for m in (model, load_model(os.path.join(root, "examples", "bias_state.py") + ":model")):
        gen = tmp_path / m.name
        generate(m, str(gen), examples=False)
        r = robustness.fuzz(2000, seed=7, real=real, gen=str(gen))  # any violation raises with its report
        assert r["executions"] == 2000 and r["accepted"] > 2000 and r["rejected"] > 2000
        assert r["worst_norm_error"] <= (1e-5 if real == "float" else 1e-12)


@needs_cc
@needs_broad
def test_bench_runs_the_model_file_beside_the_builtin():
    """``epahrs bench --model epahrs/models/default.py:model``: the model, named like the
    built-in estimator, is its own column, ``epahrs (model)``, with the built-in's figures
    on the 8 BROAD trials (measured equal to 1e-12°)."""
    from epahrs.evaluation.bench import bench

    res = bench(_trials(), estimators=("epahrs",), models=(model,))
    ours, theirs = res["groups"]["all"]["epahrs (model)"], res["groups"]["all"]["epahrs"]
    assert all(abs(ours[k] - theirs[k]) <= 1e-9 for k in ours)
