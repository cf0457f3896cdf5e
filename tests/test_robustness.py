"""Robustness of the estimator itself: the C config check, saturated and over-range
sensors, recovery after bursts of bad samples, a seeded fuzz run under ASan/UBSan and a
long run. (Input checks of the Python API: test_estimator; of the CLI: test_cli_errors.)"""

import math
import shutil

import numpy as np
import pytest

from epahrs import Estimator, preset
from epahrs.evaluation import robustness
from epahrs.models.default import model
from epahrs.codegen.build import build
from epahrs.config import PRESETS
from epahrs.evaluation import recovery
from epahrs.data import scenarios
from epahrs.evaluation.methods import make_ours
from epahrs.symbolic import initial
from epahrs.symbolic import quaternion as quat

ACC, MAG = np.array([0.3, -0.2, 9.7]), np.array([20.0, 5.0, 38.0])
GYR = np.array([0.01, -0.02, 0.03])


@pytest.fixture(scope="module")
def lib():
    return build(model, "double")


def c_est(lib, config="scenarios"):
    return make_ours(preset(config) if isinstance(config, str) else config, "c", "double", lib=lib)


def test_config_check_accepts_the_presets_and_refuses_each_field(lib):
    """epahrs_config_check refuses each field of the parameter table out of its range
    (and NaN), as Config does."""
    for name in PRESETS:
        assert c_est(lib, name).config_check() == 0
    for p in model.parameters:
        if p.whole:
            bads = (int(p.lo) - 1, int(p.hi) + 1, p.lo + 0.5, math.nan)
        else:
            bads = [math.nan, p.lo if p.lo_open else p.lo - max(1.0, abs(p.lo))]
            bads += [p.hi] if p.hi_open else ([] if math.isinf(p.hi) else [p.hi + 1])
        for bad in bads:
            c = c_est(lib)
            setattr(c.c_config, p.name, bad)
            assert c.config_check() == -7, (p.name, bad)
            with pytest.raises(ValueError, match="C status -7"):
                c.init(acc=ACC, mag=MAG)


def test_saturated_accelerometer_is_left_out_of_the_solve(lib):
    py = Estimator("scenarios", solver="embedded").init(acc=ACC, mag=MAG)
    c = c_est(lib).init(acc=ACC, mag=MAG)
    full = preset("scenarios").acc_range
    for k in range(60):
        acc = np.array([full, -full, full]) if 20 <= k < 30 else ACC
        x_py = py.update(GYR, acc, MAG, 0.01)
        x_c = c.update(GYR, acc, MAG, 0.01)
        assert np.abs(x_py - x_c).max() <= 1e-12
        acc_weight = py.weights[[term.name for term in py.model.terms].index("acc")]
        assert (acc_weight == 0) == (20 <= k < 30)  # off while saturated


def test_gyro_over_range_reinitialises_from_acc_and_mag(lib):
    """After an over-range the gyro is left out and the start-up schedule starts again:
    the estimate goes to what the vector measurements say (TRIAD) within a second,
    where it would take the nominal gain far longer."""
    cfg = preset("scenarios")
    turn = quat.from_rotvec([0.5, -0.3, 1.2])  # the body turned by 76° while the gyro was over range
    acc2, mag2 = quat.rotate_to_body(turn, ACC), quat.rotate_to_body(turn, MAG)
    over = np.array([cfg.gyr_range, 0.0, 0.0])
    errors = {}
    for first in ("over", "in_range"):
        py = Estimator(cfg, solver="embedded").init(acc=ACC, mag=MAG)
        c = c_est(lib).init(acc=ACC, mag=MAG)
        for _ in range(300):  # past the first start-up ramp
            py.update(GYR, ACC, MAG, 0.01)
            c.update(GYR, ACC, MAG, 0.01)
        bias = py.bias
        gyr0 = over if first == "over" else np.zeros(3)
        for k in range(100):
            gyr = gyr0 if k == 0 else np.zeros(3)
            x_py, x_c = py.update(gyr, acc2, mag2, 0.01), c.update(gyr, acc2, mag2, 0.01)
            assert np.abs(x_py - x_c).max() <= 1e-12
            if k == 0 and first == "over":
                assert py.signal("time")[0] == pytest.approx(0.01)  # schedule restarted
                assert c.signal("time")[0] == pytest.approx(0.01)
                assert np.abs(py.bias - bias).max() <= 1e-12  # bias kept
        triad = initial.triad(acc2, mag2, py.reference_field, cfg.up())
        errors[first] = math.degrees(2 * math.acos(min(1.0, abs(float(x_py[:4] @ np.asarray(triad))))))
    print(errors)
    assert errors["over"] <= 1.5 and errors["in_range"] >= 10 * errors["over"]  # measured 1.2° and 72°
    c = c_est(lib).init(acc=ACC, mag=MAG)
    before = bytes(c.state)
    with pytest.raises(ValueError, match="C status -2"):  # the gyro bridge cannot bridge an over-range
        c.propagate(over, 0.01)
    assert bytes(c.state) == before
    with pytest.raises(ValueError, match="the gyro cannot bridge this sample"):
        Estimator(cfg, solver="embedded").init(acc=ACC, mag=MAG).propagate(over, 0.01)


@pytest.mark.parametrize("turn, axis", [(7.0, [1, 0, 0]), (6.4, [1, 1, 1]), (6.2, [1, 1, 1])])
def test_a_dt_too_long_for_the_gyro_is_refused(lib, turn, axis):
    """|gyr| dt > 2π is refused by C and Python alike, the state kept. On a diagonal
    axis the C's first test, (|g_x| + |g_y| + |g_z|) dt ≤ 2π, fails at 6.2 rad too
    (10.7), and the exact test on the squares must accept it."""
    py = Estimator("scenarios", solver="embedded").init(acc=ACC, mag=MAG)
    c = c_est(lib).init(acc=ACC, mag=MAG)
    gyr, dt = turn * np.array(axis) / np.linalg.norm(axis), 1.0
    if turn < 2 * math.pi:
        assert np.abs(py.update(gyr, ACC, MAG, dt) - c.update(gyr, ACC, MAG, dt)).max() <= 1e-12
        return
    before, state = bytes(c.state), np.concatenate([py.x, py.s])
    with pytest.raises(ValueError, match="C status -5"):
        c.update(gyr, ACC, MAG, dt)
    with pytest.raises(ValueError, match="too long for the gyro"):
        py.update(gyr, ACC, MAG, dt)
    assert bytes(c.state) == before and np.array_equal(np.concatenate([py.x, py.s]), state)


@pytest.mark.parametrize("field, status", [("acc", -3), ("mag", -4)])
def test_a_zero_vector_of_signed_zeros_is_refused(lib, field, status):
    """A vector whose every component is ±0 (the C tests the bits) is refused by both;
    one nonzero component, however small, passes the test."""
    py = Estimator("scenarios", solver="embedded").init(acc=ACC, mag=MAG)
    c = c_est(lib).init(acc=ACC, mag=MAG)
    sample = {"acc": ACC, "mag": MAG}
    small = np.array([0.0, -1e-3, 0.0]) * np.linalg.norm(sample[field])
    sample[field] = np.array([-0.0, 0.0, -0.0])
    before = bytes(c.state)
    with pytest.raises(ValueError, match=f"C status {status}"):
        c.update(GYR, sample["acc"], sample["mag"], 0.01)
    with pytest.raises(ValueError, match=f"{field} is a zero vector"):
        py.update(GYR, sample["acc"], sample["mag"], 0.01)
    assert bytes(c.state) == before
    sample[field] = small
    assert np.abs(py.update(GYR, sample["acc"], sample["mag"], 0.01)
                  - c.update(GYR, sample["acc"], sample["mag"], 0.01)).max() <= 1e-12


#: Samples to recover after each 0.5-s burst (50 samples) on paper-sim, measured
#: (README "Robustness") and given 50 % room; None would mean never.
RECOVERY_BOUND = {"nan": 1836, "nan_acc_mag": 332, "acc_saturated": 318, "mag_spike": 10, "gyro_over_range": 1655}


@pytest.mark.parametrize("kind", recovery.BURSTS)
def test_recovers_after_a_burst_of_bad_samples(kind):
    r = recovery.recovery(kind)
    print(kind, r)
    assert r["samples_to_recover"] is not None and r["samples_to_recover"] <= RECOVERY_BOUND[kind]
    dt = scenarios.paper_sim().recording.dt
    # Each over-range sample restarts the schedule's clock (to dt): the last at 40.49 s.
    after = r["run_s"] - (recovery.AT_S + recovery.BURST_S - dt) + dt
    expect = after if kind == "gyro_over_range" else r["run_s"]
    assert abs(r["schedule_time_s"] - expect) <= 1e-6


@pytest.mark.skipif(not shutil.which("cc"), reason="needs a C compiler")
@pytest.mark.parametrize("real", ["double", "float"])
def test_seeded_fuzz_under_sanitizers(real):
    r = robustness.fuzz(5000, seed=7, real=real)  # any violation raises with its report
    print(r)
    assert r["executions"] == 5000 and r["accepted"] > 10_000 and r["rejected"] > 10_000
    assert r["worst_norm_error"] <= (1e-5 if real == "float" else 1e-12)


@pytest.mark.skipif(not shutil.which("cc"), reason="needs a C compiler")
def test_long_run_stays_finite_unit_and_bounded():
    r = robustness.longrun(300_000, "float")
    print(r)
    assert r["rejected"] == 0 and r["nonfinite"] == 0
    assert r["max_norm_deviation"] <= 1e-6
    assert r["max_abs_bias"] <= preset("scenarios").bias_max
    # Regression guard: measured 0.852° (default preset, float, 300,000 samples; 0.987°
    # with the magnetometer's online calibration on, which on this perfectly calibrated
    # stream follows its fit's noise in steps of 0.5 % of the norm); the former preset's
    # 1.34° must fail, so the bound is the measured value plus 13 %.
    assert r["rms_error_deg"] <= 0.96
