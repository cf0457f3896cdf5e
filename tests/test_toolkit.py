"""The toolkit: a model declared once, through IPOPT, the generic Gauss-Newton and C.

Independent references: the built-in model's hand-derived step, IPOPT's optimum (the
fixed point of IRLS is the minimiser of the robust cost), automatic differentiation
against finite differences, and the model checks against models broken on purpose.
"""

import os
import re
import shutil
import subprocess
import sys
import textwrap

import casadi as ca
import numpy as np
import pytest

from epahrs.codegen.build import c_compiler_available
from epahrs.engines import ModelEstimator
from epahrs.toolkit import (Cauchy, Huber, Loss, Model, ModelError, at_sample, rotate_to_body,
                            time_weight)
from epahrs.codegen.generate import sources
from epahrs.evaluation.compare import compare_model, runs
from epahrs.toolkit.files import load_model
from reference import problem
from reference.dynamics import nominal_problem_function, runtime_vector

needs_cc = pytest.mark.skipif(not c_compiler_available(), reason="needs a C compiler")

TILT_MODEL = textwrap.dedent('''
    import casadi as ca
    from epahrs.toolkit import Huber, Model, normalize, rotate_to_body, time_weight

    def build():
        m = Model("tilt_heading")
        q = m.quaternion("q")
        tau_acc, tau_mag = m.parameter("tau_acc"), m.parameter("tau_mag")
        delta = m.parameter("delta", 0.05, lo=0, hi=ca.inf, lo_open=True, hi_open=True, doc="Huber threshold")
        m.term("acc", rotate_to_body(q.x, -m.gravity) / m.g0 - m.acc / m.g0,
               weight=time_weight(m.dt, tau_acc), loss=Huber(delta))
        up_b = rotate_to_body(q.hat, m.up)
        north_b = normalize(m.mag - ca.dot(m.mag, up_b) * up_b)
        m.term("heading", ca.dot(rotate_to_body(q.x, m.east), north_b), weight=time_weight(m.dt, tau_mag))
        m.term("prior", q.hat - q.x)
        return m
''')


@pytest.mark.parametrize("loss", [Huber(0.3), Cauchy(0.3), Loss(lambda s: 2 * (ca.sqrt(1 + s) - 1), "soft_l1")])
def test_loss_weight_is_the_derivative(loss):
    """``ρ'`` (the IRLS weight) against a central finite difference of ``ρ``."""
    s = ca.SX.sym("s")
    rho, weight = ca.Function("r", [s], [loss.rho(s)]), ca.Function("w", [s], [ca.SX(loss.weight(s))])
    for v in (1e-4, 0.05, 0.5, 3.0):
        fd = (float(rho(v + 1e-7)) - float(rho(v - 1e-7))) / 2e-7
        assert float(weight(v)) == pytest.approx(fd, rel=1e-6)
    assert float(weight(1e-9)) == pytest.approx(1.0, rel=1e-6)  # least squares near zero


def test_irls_reaches_the_robust_optimum(tmp_path):
    """Gauss-Newton with IRLS weights converges to IPOPT's minimiser of the robust
    cost, also where the Huber loss is far in its linear part (a 2 g disturbance)."""
    path = tmp_path / "tilt.py"
    path.write_text(TILT_MODEL)
    model = load_model(f"{path}:build")
    params = {"frame": "NED", "tau_acc": 0.01, "solve_tol": 1e-12, "solve_max_iter": 100}
    gn, ip = ModelEstimator(model, "embedded", params), ModelEstimator(model, "ipopt", params)
    rng = np.random.default_rng(1)
    for _ in range(20):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        acc = rotate_to_body(q, np.array([0, 0, -9.81])) + rng.normal(size=3) * 20
        mag, gyr = rotate_to_body(q, np.array([0.5, 0, 0.866])), rng.normal(size=3) * 0.1
        for est in (gn, ip):
            est.init(x=q, h=[0.5, 0, 0.866])
            est.update(gyr, acc, mag, 0.01)
        assert np.abs(gn.x - ip.x).max() <= 1e-8
        assert gn.iterations > 1


@needs_cc
def test_model_outside_the_package_end_to_end(tmp_path):
    """A model file in a temporary folder: IPOPT, Gauss-Newton, C double and float,
    through the public API and the command line."""
    path = tmp_path / "my_model.py"
    path.write_text(TILT_MODEL)
    model = load_model(f"{path}:build")
    res = runs(model, samples=300)
    q = slice(0, 4)
    from epahrs.evaluation import metrics

    for real, tol in (("double", 0.01), ("float", 0.05)):
        assert metrics.error_angles(res[f"c_{real}"][:, q], res["ipopt"][:, q])[0].max() <= tol
    assert np.abs(res["c_double"] - res["python"]).max() <= 1e-10
    assert metrics.error_angles(res["python"][:, q], res["ipopt"][:, q])[0].max() <= 0.01
    # The estimate converges from the scenario's 90° start toward the truth.
    from epahrs.data import scenarios

    truth = scenarios.scenario("paper-sim").recording.q[1:301]
    err = metrics.error_angles(res["c_double"][:, q], truth)[0]
    # Measured 89.96° → 85.52° over 3 s (the Huber loss caps the correction of a large
    # error); a term that lost its effect or its sign would leave the error near 90°.
    assert err[0] - err[-1] >= 4.0
    # The command line, with the same file.
    out = tmp_path / "gen"
    cli = subprocess.run([sys.executable, "-m", "epahrs.cli", "generate", "--model", f"{path}:build", "--out",
                          str(out)], capture_output=True, text=True)
    assert cli.returncode == 0, cli.stderr
    header = (out / "include" / "tilt_heading.h").read_text()
    for api in ("tilt_heading_init(", "tilt_heading_update(", "tilt_heading_get_q(", "tilt_heading_strerror(",
                "tilt_heading_real delta;", "TILT_HEADING_OK"):
        assert api in header
    make = subprocess.run(["make", "-s", "-C", str(out)], capture_output=True, text=True)
    assert make.returncode == 0, make.stderr
    assert compare_model(model, samples=100)["ok"]


def test_at_sample_turns_a_reading_as_the_body_turns():
    """``at_sample(v, ω, lag)``: a vector fixed in N, seen in the body frame ``lag``
    before the sample, in the body frame at the sample, against the exact rotation by
    ``−ω lag`` (scipy): first order, so off by ``½ |ω lag|² |v|`` at most, where ``v``
    is perpendicular to ``ω`` (random ω and v, ``|ω lag|`` = 0.02 rad: measured 0.99998
    of that bound at most); the opposite turn would be off by up to ``2 |ω lag| |v|``,
    200 times the bound."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(3)
    w, v, lag = ca.SX.sym("w", 3), ca.SX.sym("v", 3), ca.SX.sym("lag")
    turn = ca.Function("turn", [v, w, lag], [at_sample(v, w, lag)])
    worst = 0.0
    for _ in range(200):
        omega, vec = rng.normal(size=3), rng.normal(size=3) * 10
        omega *= 4.0 / np.linalg.norm(omega)  # 4 rad/s over 5 ms: 0.02 rad
        exact = Rotation.from_rotvec(-omega * 0.005).apply(vec)
        err = np.linalg.norm(np.array(turn(vec, omega, 0.005)).ravel() - exact)
        worst = max(worst, err / (0.5 * 0.02 ** 2 * np.linalg.norm(vec)))
    assert worst <= 1.001, worst


def _base():
    m = Model("broken")
    q = m.quaternion("q")
    return m, q


def _refused(build, match):
    with pytest.raises(ModelError, match=match):
        m = build()
        m.build()


def test_bad_models_are_refused_naming_the_culprit():
    def no_state():
        m, q = _base()
        m.term("prior", q.hat - q.x)
        m.term("acc_only", m.acc / m.g0)
        return m

    _refused(no_state, "term 'acc_only'.*does not depend on the state")

    def row_residual():
        m, q = _base()
        m.term("prior", (q.hat - q.x).T)
        return m

    _refused(row_residual, "term 'prior'.*column vector")

    def wrong_prediction():
        m, q = _base()
        a = m.vector("a", 3)
        m.predict(a, ca.vertcat(a.prev, 0))
        m.term("prior", q.hat - q.x)
        m.term("a_prior", a.hat - a.x)
        return m

    _refused(wrong_prediction, "prediction of block 'a' has shape")

    def no_range():
        m, _ = _base()
        m.parameter("gain", 1.0)
        return m

    _refused(no_range, "parameter 'gain' has no range")

    def twice():
        m, q = _base()
        m.term("prior", q.hat - q.x)
        m.term("prior", q.hat - q.x)
        return m

    _refused(twice, "term 'prior' added twice")

    def twice_param():
        m, _ = _base()
        m.parameter("tau_acc")
        m.parameter("tau_acc")
        return m

    _refused(twice_param, "parameter 'tau_acc' declared twice")

    def state_weight():
        m, q = _base()
        m.term("prior", q.hat - q.x, weight=q.x[0] ** 2)
        return m

    _refused(state_weight, "term 'prior'.*weight depends on the state")

    def foreign():
        m, q = _base()
        k = ca.SX.sym("k")
        m.term("prior", k * (q.hat - q.x))
        return m

    _refused(foreign, "uses 'k', not a symbol of this model")

    def undetermined():
        m, q = _base()
        m.vector("b", 3)
        m.term("prior", q.hat - q.x)
        return m

    _refused(undetermined, "do not determine b")

    def short_columns():
        m, _ = _base()
        m.vector("b", 3, columns=("bx", "by"))
        return m

    _refused(short_columns, "block 'b': columns must be 3 names")

    def taken_columns():
        m, _ = _base()
        m.vector("b", 3, columns=("bx", "by", "bz"))
        m.signal("lp", 3, columns=("bx", "u", "v"))
        return m

    _refused(taken_columns, "signal 'lp': columns .* take one of another block or signal")

    def no_quaternion():
        m = Model("broken")
        a = m.vector("a", 3)
        m.term("a_prior", a.hat - a.x)
        return m

    _refused(no_quaternion, "no quaternion block")

    def two_quaternions():
        m, _ = _base()
        m.quaternion("p")
        return m

    _refused(two_quaternions, "exactly one quaternion")


def test_load_model_errors(tmp_path):
    path = tmp_path / "m.py"
    path.write_text("x = 1\n")
    with pytest.raises(ValueError, match="defines no 'model'"):
        load_model(f"{path}:model")
    with pytest.raises(ValueError, match="is not an epahrs.toolkit.Model"):
        load_model(f"{path}:x")
    with pytest.raises(ValueError, match="no file"):
        load_model(f"{tmp_path / 'missing.py'}:model")
    with pytest.raises(ValueError, match="FILE.py:NAME"):
        load_model(str(path))


@needs_cc
def test_a_term_added_in_one_place_reaches_every_engine():
    """One more term (a pull of the acceleration to zero) in the declaration: IPOPT,
    the Python solver and the C all move, and agree."""
    def model(extra):
        m = Model("extra_term" if extra else "base_term")
        q, a = m.quaternion("q"), m.vector("a", 3)
        m.term("acc", rotate_to_body(q.x, a.x - m.gravity) / m.g0 - m.acc / m.g0, weight=time_weight(m.dt, 0.5))
        m.term("q_prior", q.hat - q.x)
        m.term("a_prior", (a.hat - a.x) / m.g0)
        if extra:
            m.term("a_zero", a.x / m.g0, weight=10.0)
        return m

    base, extra = runs(model(False), samples=50), runs(model(True), samples=50)
    for r in (base, extra):
        assert np.abs(r["c_double"] - r["python"]).max() <= 1e-10
        assert np.abs(r["python"] - r["ipopt"]).max() <= 1e-3  # each solve within solve_tol
    # The extra term shrinks the acceleration estimate in all three.
    for engine in ("ipopt", "python", "c_double"):
        # measured 0.0037 of the base in each; without the term's effect it is 1
        assert np.abs(extra[engine][:, 4:7]).mean() <= 0.01 * np.abs(base[engine][:, 4:7]).mean()


@needs_cc
def test_c_getters_and_errors_match_python():
    """One getter per block, the status codes of bad input, and the parameters' ranges
    in C as in Python."""
    from epahrs.engines.clib import CModel

    model = load_model(os.path.join(os.path.dirname(__file__), "..", "examples", "bias_state.py") + ":model")
    c, py = CModel(model, "double"), ModelEstimator(model, "embedded")
    acc, mag = np.array([0.1, 0.2, 9.8]), np.array([0.3, 0.1, -0.5])
    for est in (c, py):
        est.init(acc=acc, mag=mag)
        for k in range(5):
            est.update([0.01, -0.02, 0.03 * k], acc, mag, 0.01)
    for name in ("q", "a", "b"):
        assert np.abs(c.block(name) - py.block(name)).max() <= 1e-12
    assert np.abs(c.euler - py.euler).max() <= 1e-12
    before = c.estimate
    with pytest.raises(ValueError, match="accelerometer sample not finite or zero"):
        c.update([0, 0, 0], [0, 0, 0], mag, 0.01)
    with pytest.raises(ValueError, match="dt not finite"):
        c.update([0, 0, 0], acc, mag, -1)
    assert np.array_equal(c.estimate, before)
    bad = CModel(model, "double", params={"tau_bias": 5.0})
    bad.c_config.tau_bias = -1.0
    assert bad.config_check() == -7
    with pytest.raises(ValueError, match="out of range"):
        ModelEstimator(model, params={"tau_bias": -1.0})


@needs_cc
def test_readme_model_runs(tmp_path):
    """The README's model, as a user copies it into a file."""
    readme = open(os.path.join(os.path.dirname(__file__), "..", "README.md")).read()
    code = readme.split("# my_model.py\n", 1)[1].split("```", 1)[0]
    (tmp_path / "my_model.py").write_text(code)
    res = compare_model(load_model(f"{tmp_path / 'my_model.py'}:model"), samples=100)
    assert res["ok"] and res["max_angle_diff_deg"] <= 0.01


def test_param_option_parses_by_kind():
    from epahrs.toolkit.files import parse_params

    model = load_model(os.path.join(os.path.dirname(__file__), "..", "examples", "huber_accelerometer.py") + ":model")
    assert parse_params(model, "huber_acc=0.1, frame=NED,solve_max_iter=3,tau_mag=inf") == {
        "huber_acc": 0.1, "frame": "NED", "solve_max_iter": 3, "tau_mag": float("inf")}
    with pytest.raises(ValueError, match="no parameter 'nope'"):
        parse_params(model, "nope=1")
    with pytest.raises(ValueError, match="huber_acc must be a number"):
        parse_params(model, "huber_acc=big")
    with pytest.raises(ValueError, match="out of range"):
        ModelEstimator(model, params=parse_params(model, "huber_acc=-1"))


def test_estimator_takes_a_model():
    from epahrs import Estimator, preset

    model = load_model(os.path.join(os.path.dirname(__file__), "..", "examples", "bias_state.py") + ":model")
    est = Estimator(model=model, solver="embedded", params={"tau_bias": 50.0})
    assert isinstance(est, ModelEstimator) and est.params[[p.name for p in model.parameters].index("tau_bias")] == 50
    est.init(acc=[0, 0, 9.81], mag=[0.3, 0, -0.5])  # level in ENU, body x north: yawed by 90°
    x = est.update([0.01, 0, 0], [0, 0, 9.81], [0.3, 0, -0.5], 0.01)
    assert x.shape == (10,)
    # One sample turned by the gyro (1e-4 rad about body x), pulled back toward level
    # by the tilt gain 1 − e^(−Δt/τ_acc) (measured 1.01 times it; the bias and the
    # acceleration, free too, take little of the correction at the first sample).
    from epahrs.symbolic import quaternion as quat

    q0 = np.array([np.sqrt(0.5), 0, 0, np.sqrt(0.5)])
    turned = quat.product(q0, quat.exp(0.5 * np.array([1e-4, 0, 0])))
    gain = 1 - np.exp(-0.01 / est.params[[p.name for p in model.parameters].index("tau_acc")])
    assert 0.9 * gain * 1e-4 <= quat.angle(quat.error(x[:4], turned)) <= 1.1 * gain * 1e-4
    builtin = Estimator("scenarios", params={"tau_acc": 1.0})  # the built-in model: over the preset's
    values = dict(zip([p.name for p in builtin.model.parameters], builtin.params))
    assert values["tau_acc"] == 1.0 and values["bias_gain"] == preset("scenarios").bias_gain != 0
    with pytest.raises(ValueError, match="model 'epahrs' has no parameter 'nope'"):
        Estimator(params={"nope": 1.0})
    with pytest.raises(ValueError, match="model 'bias_state' has no preset 'paper'"):
        Estimator("paper", model=model)


_BAD = [float("nan"), float("inf"), -float("inf"), 0.0, 1e300, -1e-300, 3.0]


def _as_c(v, real):
    """``v`` as the C receives it (1e300 is inf in float)."""
    with np.errstate(over="ignore"):
        return np.asarray(v, dtype=np.float32 if real == "float" else float)


@needs_cc
@pytest.mark.parametrize("real", ["double", "float"])
def test_model_c_refuses_bad_input_and_keeps_its_state(real):
    """Seeded garbage (NaN, inf, zero, huge) into a model's C: every refusal has the
    status the inputs call for and leaves the state bit for bit; every accepted update
    leaves a finite state with a unit quaternion."""
    from epahrs.engines.clib import CModel

    model = load_model(os.path.join(os.path.dirname(__file__), "..", "examples", "cauchy_magnetometer.py") + ":model")
    c = CModel(model, real)
    c.init(acc=[0.1, 0.2, 9.8], mag=[0.3, 0.1, -0.5])
    rng = np.random.default_rng(7)
    accepted = refused = 0
    for _ in range(3000):
        gyr, acc, mag = (np.where(rng.random(3) < 0.15, rng.choice(_BAD, 3), rng.normal(size=3) * s)
                         for s in (1.0, 10.0, 1.0))
        dt = rng.choice([0.01, 0.0, -0.01, float("nan"), 1e9]) if rng.random() < 0.2 else 0.01
        before = c.estimate
        try:
            x = c.update(gyr, acc, mag, dt)
        except ValueError as err:
            refused += 1
            assert np.array_equal(c.estimate, before)
            if not np.all(np.isfinite(_as_c(gyr, real))):
                assert "gyro sample" in str(err)
            elif not (np.all(np.isfinite(_as_c(acc, real))) and np.any(_as_c(acc, real) != 0)):
                assert "accelerometer sample" in str(err)
            continue
        accepted += 1
        assert np.all(np.isfinite(x)) and abs(np.linalg.norm(x[0:4]) - 1) < 1e-3
    assert accepted > 500 and refused > 500


def test_the_builtin_problem_declared_with_the_public_api():
    """The Huber example with its threshold out of reach is the built-in per-sample
    problem with the acceleration jointly with the tilt (the paper's model) written with
    the public API: on the same prediction and sample its IPOPT optimum is the reference
    IPOPT's (``reference.problem.ipopt_solver`` on the weights after the start-up ramp)."""
    from epahrs.config import preset

    model = load_model(os.path.join(os.path.dirname(__file__), "..", "examples", "huber_accelerometer.py") + ":model")
    dt, h = 0.01, np.array([0.0, 0.5, -0.866])
    est = ModelEstimator(model, "ipopt", {"huber_acc": 1e9, "tau_acc": 0.05, "tau_mag": 0.2})
    cfg = preset("default", tau_acc=0.05, tau_mag=0.2, joint_accel=True)
    w = np.array(nominal_problem_function()(dt, runtime_vector(cfg, h))).ravel()
    builtin = problem.ipopt_solver()
    rng = np.random.default_rng(5)
    for _ in range(10):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        x_prev = np.r_[q, rng.normal(size=3)]
        acc, mag = rng.normal(size=3) * 3 + rotate_to_body(q, [0, 0, 9.81]), rng.normal(size=3)
        est.init(x=x_prev, h=h)
        x = est.update([0, 0, 0], acc, mag, dt)
        xhat = est.prediction
        assert np.allclose(xhat[4:7], x_prev[4:7] * np.exp(-dt / cfg.accel_tau), rtol=1e-12)
        ref = np.array(builtin(x0=xhat, p=np.r_[xhat, acc, mag / np.linalg.norm(mag), w], lbg=0, ubg=0)["x"]).ravel()
        assert np.abs(x - ref).max() <= 1e-8


def test_python_init_refuses_a_zero_quaternion():
    model = load_model(os.path.join(os.path.dirname(__file__), "..", "examples", "bias_state.py") + ":model")
    with pytest.raises(ValueError, match="quaternion block 'q' is zero"):
        ModelEstimator(model).init(x=np.zeros(model.nx), h=[1, 0, 0])
    with pytest.raises(ValueError, match="acc is a zero vector"):
        ModelEstimator(model).init(acc=[0, 0, 0], mag=[1, 0, 0])


@needs_cc
@pytest.mark.parametrize("real", ["double", "float"])
def test_model_batch_log_is_the_per_sample_rule(real):
    """``CModel.run_log`` (the rule of ``run --model`` in C) against per-sample
    ``update`` calls with the same rule: equal bit for bit, a refused sample bridged by
    the gyro (``propagate``), one without a gyro skipped, and the next ``dt`` from the
    last accepted one."""
    from epahrs.engines.clib import CModel

    model = load_model(os.path.join(os.path.dirname(__file__), "..", "examples", "huber_accelerometer.py") + ":model")
    rng = np.random.default_rng(2)
    n = 400
    t = np.cumsum(rng.uniform(0.008, 0.012, n))
    gyr, acc, mag = rng.normal(size=(n, 3)) * 0.3, rng.normal(size=(n, 3)) + [0, 0, 9.81], rng.normal(size=(n, 3))
    acc[[50, 51, 200]] = np.nan
    batch, single = CModel(model, real).init(acc=acc[0], mag=mag[0]), CModel(model, real).init(acc=acc[0], mag=mag[0])
    gyr[300] = np.nan
    x, _, outcome = batch.run_log(t, gyr, acc, mag)
    assert np.flatnonzero(outcome == 1).tolist() == [50, 51, 200]  # bridged by the gyro
    assert np.flatnonzero(outcome == 2).tolist() == [300]  # no gyro either: skipped
    last, expect = 0, [single.estimate]
    for k in range(1, n):
        try:
            expect.append(single.update(gyr[k], acc[k], mag[k], t[k] - t[last]))
            last = k
        except ValueError:
            try:
                expect.append(single.propagate(gyr[k], t[k] - t[last]))
                last = k
            except ValueError:
                expect.append(expect[-1])
    assert np.array_equal(x, np.array(expect))


DIP_MODEL = textwrap.dedent('''
    import casadi as ca
    from epahrs.toolkit import Model, normalize, rotate_to_body, time_weight

    model = Model("dip_state", doc="attitude and the field's dip")
    q = model.quaternion("q")
    tau_acc, tau_mag = model.parameter("tau_acc"), model.parameter("tau_mag")
    a_n, m_n = normalize(model.acc), normalize(model.mag)
    up_dot = ca.dot(a_n, m_n)  # at rest the accelerometer reads +up: −sin(dip)
    dip = model.vector("dip", 1, unit="rad", doc="the field's dip below the horizontal",
                       init=ca.atan2(-up_dot, ca.norm_2(m_n - up_dot * a_n)))
    field = ca.cos(dip.x) * model.north - ca.sin(dip.x) * model.up
    model.term("acc", (rotate_to_body(q.x, -model.gravity) - model.acc) / model.g0,
               weight=time_weight(model.dt, tau_acc))
    model.term("mag", rotate_to_body(q.x, field) - m_n, weight=time_weight(model.dt, tau_mag))
    model.term("q_prior", q.hat - q.x)
    model.term("dip_prior", dip.hat - dip.x, weight=100.0)
''')


@needs_cc
def test_float_c_of_a_model_does_float_arithmetic_only(tmp_path):
    """A model whose terms call cos and sin, and its init atan2: the float kernels call
    their float twins, build with -Wdouble-promotion -Werror (the model's Makefile),
    link no double libm function, and the header names what it takes from libm."""
    path = tmp_path / "dip.py"
    path.write_text(DIP_MODEL)
    out = tmp_path / "gen"
    cli = subprocess.run([sys.executable, "-m", "epahrs.cli", "generate", "--model", f"{path}:model", "--out",
                          str(out)], capture_output=True, text=True)
    assert cli.returncode == 0, cli.stderr
    header = (out / "include" / "dip_state.h").read_text()
    assert "From libm (double/float build): atan2/atan2f, cos/cosf, sin/sinf, sqrt/sqrtf." in header
    make = subprocess.run(["make", "-s", "-C", str(out)], capture_output=True, text=True)
    assert make.returncode == 0, make.stderr
    assert "-Wdouble-promotion" in (out / "Makefile").read_text()
    # (the compiler may fuse sin and cos of one angle into sincos)
    for real, suffix in (("float", "f"), ("double", "")):
        nm = subprocess.run(["nm", "-u", str(out / "build" / f"libdip_state_{real}.a")], capture_output=True,
                            text=True).stdout
        called = {n for n in re.findall(r"U (\w+)", nm) if not n.startswith("_") and n not in ("memcpy", "memset")
                  and "kernel" not in n}
        assert {"atan2" + suffix, "sqrt" + suffix} <= called, (real, called)
        assert called <= {f + suffix for f in ("atan2", "cos", "sin", "sincos", "sqrt")}, (real, called)


def test_a_model_sets_its_own_solver_settings(tmp_path):
    """The dip model's full-field residual is nonlinear in the dip. At the defaults (two
    steps before the stopping rule may stop: the rate measured) its C is 2.8e-4° (double)
    and 3.2e-4° (float) from IPOPT on paper-sim (measured on the whole scenario with
    ``epahrs compare``; here its first 2,000 updates, bound 1e-3°). With
    ``model.solver(min_steps=1)`` one step may stop, rated as quadratic convergence: it
    lands 0.058° away, and ``compare`` says that the loop stops early and what to try.
    The settings are the defaults of its config."""
    from epahrs.evaluation import metrics
    from epahrs.evaluation.compare import compare_model, format_comparison

    path = tmp_path / "dip.py"
    path.write_text(DIP_MODEL)
    model = load_model(f"{path}:model")
    assert model.build().min_iterations == 2 and "MIN_ITER 2 " in sources(model, examples=False)["src/dip_state.c"]
    res = runs(model, samples=2000)
    for real in ("c_double", "c_float"):
        assert metrics.error_angles(res[real][:, :4], res["ipopt"][:, :4])[0].max() <= 1e-3, real
    path.write_text(DIP_MODEL + "model.solver(min_steps=1)\n")
    failed = compare_model(load_model(f"{path}:model"), samples=1500)
    assert not failed["ok"] and failed["max_angle_diff_deg"] >= 0.05
    assert "FAIL: largest part: the Gauss-Newton loop stops early" in format_comparison(failed, "paper-sim")
    assert "model.solver(min_steps=2)" in failed["diagnosis"]
    path.write_text(DIP_MODEL + "model.solver(tol=1e-6, min_steps=3, max_steps=8)\n")
    model = load_model(f"{path}:model")
    defaults = dict(zip([p.name for p in model.parameters], model.defaults()))
    assert defaults["solve_tol"] == 1e-6 and defaults["solve_max_iter"] == 8 and model.build().min_iterations == 3
    assert "MIN_ITER 3 " in sources(model, examples=False)["src/dip_state.c"]
    for call, words in (("model.solver(tol=-1)", "solve_tol"), ("model.solver(min_steps=0)", "min_steps"),
                        ("model.solver(min_steps=20)", "min_steps")):
        path.write_text(DIP_MODEL + call + "\n")
        with pytest.raises(ModelError, match=words):
            load_model(f"{path}:model")


@needs_cc
def test_compare_a_model_on_the_users_own_log(tmp_path):
    """`compare --model M --input LOG`: the C and the Python run against IPOPT on a CSV
    log of the user's (a slow turn with noise, one sample with a NaN gyro that every
    engine skips alike), the figures as on a scenario."""
    from epahrs.data.simulator import simulate

    rec = simulate(lambda t: np.array([0.2, -0.1, 0.3 * np.sin(t)]), lambda t: np.zeros(3), 4.0, 100.0,
                   frame="ENU", seed=5)
    n = len(rec.t)
    cols = np.column_stack([rec.t, rec.gyr, rec.acc, rec.mag])
    cols[150, 1] = np.nan
    np.savetxt(tmp_path / "log.csv", cols, delimiter=",", comments="", fmt="%.12g",
               header="t,gyr_x,gyr_y,gyr_z,acc_x,acc_y,acc_z,mag_x,mag_y,mag_z")
    example = os.path.join(os.path.dirname(__file__), "..", "examples", "huber_accelerometer.py")
    res = subprocess.run([sys.executable, "-m", "epahrs.cli", "compare", "--model", f"{example}:model", "--input",
                          "log.csv", "--json", "c.json"], cwd=tmp_path, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    import json

    data = json.loads((tmp_path / "c.json").read_text())
    assert data["scenario"] == "log" and data["samples"] == n - 1 and data["ok"]
    # measured 1.2e-6° and 0: a skipped sample handled differently by one engine is degrees off
    assert data["max_angle_diff_deg"] <= 1e-5 and data["max_state_diff_vs_python"] <= 1e-10
    assert "log, frame ENU" in res.stdout
    builtin = subprocess.run([sys.executable, "-m", "epahrs.cli", "compare", "--input", "log.csv", "--samples", "100",
                              "--param", "tau_acc=2"], cwd=tmp_path, capture_output=True, text=True)
    assert builtin.returncode == 0 and "model epahrs: " in builtin.stdout, builtin.stderr  # the built-in model


GATED_MODEL = textwrap.dedent('''
    import casadi as ca
    from epahrs.toolkit import Model, rotate_to_body, time_weight

    model = Model("gated_offset")
    q, c = model.quaternion("q"), model.vector("c", 1)
    model.term("acc", (rotate_to_body(q.x, -model.gravity) - model.acc) / model.g0, weight=time_weight(model.dt, 1.0))
    model.term("heading", rotate_to_body(q.x, model.field) - model.mag / ca.norm_2(model.mag), weight=0.01)
    model.term("q_prior", q.hat - q.x)
    model.term("c_obs", c.x - 1, gate=ca.norm_2(model.acc) < 20)  # the only term on c
''')


@needs_cc
def test_a_refused_sample_names_its_cause(tmp_path):
    """Parameters that make a weight infinite are refused before the run, naming the
    term; a sample whose gate leaves a block free is refused by the C and the Python
    alike, and `run` says which block and which term, not only how many."""
    model = load_model(os.path.join(os.path.dirname(__file__), "..", "examples", "bias_state.py") + ":model")
    with pytest.raises(ValueError, match="with tau_bias=inf: the weight of term 'b_prior' is inf"):
        ModelEstimator(model, params={"tau_bias": float("inf")})
    (tmp_path / "gated.py").write_text(GATED_MODEL)
    n = 300
    t = np.arange(n) * 0.01
    acc = np.tile([0.0, 0.0, 9.81], (n, 1))
    acc[100] *= 3  # 29 m/s²: the gate of c_obs is off at this sample alone
    cols = np.column_stack([t, np.zeros((n, 3)), acc, np.tile([0.0, 20.0, -40.0], (n, 1))])
    np.savetxt(tmp_path / "log.csv", cols, delimiter=",", comments="", fmt="%.9g",
               header="t,gyr_x,gyr_y,gyr_z,acc_x,acc_y,acc_z,mag_x,mag_y,mag_z")
    for engine in ("c", "python"):
        res = subprocess.run([sys.executable, "-m", "epahrs.cli", "run", "--model", "gated.py:model", "--input",
                              "log.csv", "--output", "m.csv", "--engine", engine], cwd=tmp_path, capture_output=True,
                             text=True)
        assert res.returncode == 0, res.stderr
        # the sample refused by the solve is bridged by the gyro (the model's predictions read neither acc
        # nor mag), and the line says why the update refused it
        assert ("1 bridged by the gyro; the first, sample 100: no Gauss-Newton step: the terms do not "
                "determine c[0] (weighted 0 here: c_obs)") in res.stdout, res.stdout
    bad = subprocess.run([sys.executable, "-m", "epahrs.cli", "run", "--model", "examples/bias_state.py:model",
                          "--input", str(tmp_path / "log.csv"), "--output", str(tmp_path / "b.csv"), "--param",
                          "tau_bias=inf"], cwd=os.path.join(os.path.dirname(__file__), ".."), capture_output=True,
                         text=True)
    assert bad.returncode == 2 and "the weight of term 'b_prior' is inf" in bad.stderr, bad.stderr


TWO_MODELS_MAIN = r"""
#include <stdio.h>
#include "bias_state.h"
#include "huber_accelerometer.h"
int main(void) {
    bias_state_config ca; bias_state_state sa;
    huber_accelerometer_config cb; huber_accelerometer_state sb;
    const double gyr[3] = {0.01, -0.02, 0.03}, acc[3] = {0.3, -0.2, 9.8}, mag[3] = {5, 20, -40};
    double qa[4], qb[4];
    bias_state_config_default(&ca);
    huber_accelerometer_config_default(&cb);
    if (bias_state_init(&sa, &ca, acc, mag) != BIAS_STATE_OK) return 1;
    if (huber_accelerometer_init(&sb, &cb, acc, mag) != HUBER_ACCELEROMETER_OK) return 2;
    for (int k = 0; k < 100; k++) {
        if (bias_state_update(&sa, &ca, gyr, acc, mag, 0.01) != BIAS_STATE_OK) return 3;
        if (huber_accelerometer_update(&sb, &cb, gyr, acc, mag, 0.01) != HUBER_ACCELEROMETER_OK) return 4;
    }
    bias_state_get_q(&sa, qa);
    huber_accelerometer_get_q(&sb, qb);
    printf("%.17g %.17g %.17g %.17g %.17g %.17g %.17g %.17g\n", qa[0], qa[1], qa[2], qa[3], qb[0], qb[1], qb[2], qb[3]);
    return 0;
}
"""


@needs_cc
def test_two_models_link_into_one_program(tmp_path):
    """Each model's C names carry its name (`bias_state_update`, `BIAS_STATE_OK`,
    `bias_state.h`, `libbias_state_double.a`): two generated libraries link into one
    program (-Werror), and each gives what its Python Gauss-Newton run gives."""
    examples = os.path.join(os.path.dirname(__file__), "..", "examples")
    libs = []
    for name in ("bias_state", "huber_accelerometer"):
        out = tmp_path / name
        gen = subprocess.run([sys.executable, "-m", "epahrs.cli", "generate", "--model",
                              os.path.join(examples, f"{name}.py") + ":model", "--out", str(out)],
                             capture_output=True, text=True)
        assert gen.returncode == 0, gen.stderr
        make = subprocess.run(["make", "-s", "-C", str(out)], capture_output=True, text=True)
        assert make.returncode == 0, make.stderr
        libs += ["-I" + str(out / "include"), str(out / "build" / f"lib{name}_double.a")]
    (tmp_path / "main.c").write_text(TWO_MODELS_MAIN)
    cc = subprocess.run(["cc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", str(tmp_path / "main.c"),
                         *libs, "-lm", "-o", str(tmp_path / "two")], capture_output=True, text=True)
    assert cc.returncode == 0, cc.stderr
    run = subprocess.run([str(tmp_path / "two")], capture_output=True, text=True)
    assert run.returncode == 0, run.returncode
    got = np.array(run.stdout.split(), dtype=float)
    for i, name in enumerate(("bias_state", "huber_accelerometer")):
        est = ModelEstimator(load_model(os.path.join(examples, f"{name}.py") + ":model"), "embedded")
        est.init(acc=[0.3, -0.2, 9.8], mag=[5, 20, -40])
        for _ in range(100):
            est.update([0.01, -0.02, 0.03], [0.3, -0.2, 9.8], [5, 20, -40], 0.01)
        assert np.abs(got[4 * i:4 * i + 4] - est.quaternion).max() <= 1e-12, name


@pytest.mark.skipif(not shutil.which("cmake"), reason="cmake not installed")
@pytest.mark.parametrize("single", ["OFF", "ON"])
def test_cmake_builds_a_model_library(single, tmp_path):
    """A model's library has the CMakeLists.txt a firmware project would
    add_subdirectory(), with its own names (``BIAS_STATE_FLOAT``, ``libbias_state.a``)."""
    from epahrs.codegen.generate import generate

    model = load_model(os.path.join(os.path.dirname(__file__), "..", "examples", "bias_state.py") + ":model")
    src = tmp_path / "src"
    generate(model, str(src), examples=False)
    res = subprocess.run(["cmake", "-S", str(src), "-B", str(tmp_path / "b"), f"-DBIAS_STATE_FLOAT={single}",
                          "-DCMAKE_C_FLAGS=-Wall -Wextra -Werror -pedantic"], capture_output=True, text=True)
    assert res.returncode == 0, res.stdout + res.stderr
    res = subprocess.run(["cmake", "--build", str(tmp_path / "b")], capture_output=True, text=True)
    assert res.returncode == 0, res.stdout + res.stderr
    assert (tmp_path / "b" / "libbias_state.a").exists()
