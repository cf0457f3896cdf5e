"""The driver-torque estimator of eq. 23 against python-control, and its C."""

import os

import control as ct
import numpy as np
import pytest

from epahrs.engines.clib import CTorqueEstimator
from epahrs.codegen.build import build_torque
from epahrs.evaluation.torque import evaluate, run_control, run_symbolic, simulate
from epahrs.symbolic.torque import ColumnModel, balanced_realization, default_estimator, design

GEN = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "generated_torque")
MODEL = ColumnModel()


def inverse_with_correction(G, est):
    Gc = ct.tf([1 - est.p], [1, -est.p], G.dt) ** est.m
    return ct.tf(G.den[0][0], G.num[0][0], G.dt) * Gc, Gc


def test_corrected_inverse_is_proper_and_stable():
    G, H = MODEL.transfer_functions()
    est = design(G, H)
    F, _ = inverse_with_correction(G, est)
    num, den = np.trim_zeros(F.num[0][0], "f"), np.trim_zeros(F.den[0][0], "f")
    assert len(num) <= len(den)  # proper
    assert np.all(np.abs(F.poles()) < 1) and np.all(np.abs(np.roots(est.den)) < 1)
    A, *_ = balanced_realization(est)
    assert np.all(np.abs(np.linalg.eigvals(A)) < 1)


def test_g_times_corrected_inverse_is_the_correction():
    """G · (G⁻¹ G_c) = G_c: on the unit circle, and in time on a random input."""
    G, H = MODEL.transfer_functions()
    est = design(G, H, m=2, p=0.6)
    F, Gc = inverse_with_correction(G, est)
    z = np.exp(1j * np.linspace(0.01, np.pi, 50))
    assert np.abs(G(z) * F(z) - Gc(z)).max() <= 1e-9 * np.abs(Gc(z)).max()
    u = np.random.default_rng(0).standard_normal(2000)
    t = np.arange(len(u)) * G.dt
    through_f = np.asarray(ct.forced_response(F, T=t, U=u).outputs).ravel()
    both = np.asarray(ct.forced_response(G, T=t, U=through_f).outputs).ravel()
    only_gc = np.asarray(ct.forced_response(Gc, T=t, U=u).outputs).ravel()
    assert np.abs(both - only_gc).max() <= 1e-8


@pytest.mark.parametrize("m,p", [(None, 0.7), (1, 0.0), (2, 0.5), (3, 0.5)])
def test_symbolic_step_matches_python_control(m, p):
    G, H = MODEL.transfer_functions()
    est = design(G, H, m=m, p=p)
    _, _, gm, glz = simulate(MODEL)
    y_sym = run_symbolic(est, glz, gm)
    y_ctl, _ = run_control(MODEL, est, glz, gm)
    assert np.abs(y_sym - y_ctl).max() <= 1e-10


def test_reconstruction_unit_dc_gain_and_lag():
    figures, series = evaluate()
    assert figures["steady_state_error"] <= 1e-9
    # G_c = (1 − p)/(z − p) (m = 1): k samples after a step it has reached 1 − p^k, so
    # 50 % at the first k with p^k ≤ ½
    assert figures["m"] == 1
    k50 = next(k for k in range(1, 100) if figures["p"] ** k <= 0.5)
    assert figures["step_delay_50pct_s"] == pytest.approx(k50 * figures["ts"], abs=1e-12)
    # the estimate is G_c applied to the true driver torque
    est = default_estimator()
    gc = ct.tf([1 - est.p], [1, -est.p], MODEL.ts) ** est.m
    expected = np.asarray(ct.forced_response(gc, T=series["t"], U=series["driver"]).outputs).ravel()
    assert np.abs(series["symbolic"] - expected).max() <= 1e-9


@pytest.mark.parametrize("m,p", [(None, 0.7), (2, 0.5), (3, 0.2)])
def test_lag_is_the_measured_delay_of_a_ramp(m, p):
    """``lag_s()`` (the DC group delay ``m Ts / (1 − p)``) against an independent
    measurement: a driver-torque ramp through the simulated column and the estimator
    (no motor torque); once the transient has died out the estimate is the ramp
    delayed by the lag, ``Γ_d(t) − Γ̂(t) = slope · lag``. Measured to 1e-9 s; a lag
    off by 1 % (a tenth of the regression the bound must catch) is 1e-4 s away."""
    G, H = MODEL.transfer_functions()
    est = design(G, H, m=m, p=p)
    t = np.arange(int(round(3.0 / MODEL.ts)) + 1) * MODEL.ts
    slope = 2.0  # N m/s
    driver = slope * t
    column = np.asarray(ct.forced_response(MODEL.discrete(), T=t, U=np.vstack([driver, 0 * t])).outputs).ravel()
    y = run_symbolic(est, column, 0 * t)
    measured = (driver - y)[-100:] / slope
    assert np.ptp(measured) <= 1e-9  # settled: a constant delay
    assert abs(measured.mean() - est.lag_s()) <= 1e-3 * est.lag_s()


def test_generated_c_matches_symbolic():
    est = default_estimator()
    _, _, gm, glz = simulate(MODEL)
    y_sym = run_symbolic(est, glz, gm)
    y_d = CTorqueEstimator("double", lib=build_torque("double", GEN)).run(glz, gm)
    y_f = CTorqueEstimator("float", lib=build_torque("float", GEN)).run(glz, gm)
    assert np.abs(y_d - y_sym).max() <= 1e-12
    assert np.abs(y_f - y_d).max() <= 1e-4 * np.abs(y_d).max()


def test_generated_c_rejects_non_finite_input():
    c = CTorqueEstimator("double", lib=build_torque("double", GEN))
    c.step(1.0, 0.1)
    before = bytes(c.state)
    assert np.isnan(c.step(float("nan"), 0.0)) and np.isnan(c.step(0.0, float("inf")))
    assert bytes(c.state) == before


def test_refusals():
    G, H = MODEL.transfer_functions()
    with pytest.raises(ValueError, match="non-minimum-phase"):
        nmp = ct.tf(np.polymul(G.num[0][0], [1, -1.5]) / 1.5, np.polymul(G.den[0][0], [1, 0]), G.dt)
        design(nmp, ct.tf(np.polymul(H.num[0][0], [1, 0]), np.polymul(H.den[0][0], [1, 0]), H.dt))
    with pytest.raises(ValueError, match="improper"):
        design(G, H, m=0)
    for p in (1.0, -0.1, 1.5):
        with pytest.raises(ValueError, match=r"p must be in \[0, 1\)"):
            design(G, H, p=p)
    with pytest.raises(ValueError, match="share their denominator"):
        design(G, ct.tf([1.0], [1.0, -0.5], G.dt))
