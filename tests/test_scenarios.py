"""The paper's scenarios: the embedded solver against IPOPT, extreme initial errors,
non-weak accelerations, and the baselines."""

import math

import numpy as np
import pytest

from epahrs import preset
from epahrs.evaluation import metrics
from epahrs.data import scenarios
from epahrs.evaluation.methods import run_c, run_ekf, run_epahrs

SCENARIOS = {"paper-sim": scenarios.paper_sim(), "paper-exp": scenarios.paper_exp()}
#: The scenarios as long as the embedded-vs-IPOPT test needs: paper-sim's convergence
#: from 90° (10.8 s) and 10 s of tracking, paper-exp's motion (10-20 s) and its rest.
#: The whole runs: ``epahrs perf`` and ``epahrs demo``.
SHORT = {"paper-sim": scenarios.paper_sim(duration=20.0), "paper-exp": scenarios.paper_exp(duration=25.0)}


@pytest.mark.parametrize("name", sorted(SCENARIOS))
@pytest.mark.parametrize("config", ["scenarios", "paper"])
def test_embedded_solver_matches_ipopt_on_every_sample(name, config):
    scn = SHORT[name]
    ipopt = run_epahrs(scn, config, "ipopt", check_embedded=True)
    embedded = run_epahrs(scn, config, "embedded")
    angle = metrics.error_angles(embedded.q, ipopt.q)[0].max()
    print(f"{name} {config}: per sample {ipopt.max_embedded_diff:.1e}, whole run {angle:.1e}°")
    assert ipopt.ipopt_failures == 0
    assert ipopt.max_embedded_diff <= (5e-4 if config == "scenarios" else 1e-6)  # q and a (m/s²)
    assert angle <= 0.01


@pytest.mark.parametrize("init_error_deg", [90.0, 180.0])
def test_scenarios_preset_converges_from_extreme_initial_errors(init_error_deg):
    scn = scenarios.paper_sim(init_error_deg=init_error_deg)
    rec = scn.recording
    est = run_c(scn, "scenarios")  # the C engine: the Python one's to 1e-12 (test_codegen.py)
    m = metrics.summary(rec.t, est.q, rec.q, scn.score_from)
    assert metrics.error_angles(est.q[:1], rec.q[:1])[0][0] == pytest.approx(init_error_deg, abs=1e-6)
    # Regression guard: measured 10.8 s and 10.3 s, 0.543° (90° and 180°); bounds +15 %.
    assert m["convergence_time_s"] is not None and m["convergence_time_s"] <= 12.5
    assert m["rmse_total_deg"] <= 0.62


@pytest.mark.parametrize("init_error_deg", [90.0, 180.0])
def test_paper_preset_converges_within_a_second_where_the_spline_reading_diverges(init_error_deg):
    """The paper preset (prediction by the kinematic propagation of the last estimate)
    converges from extreme errors at once, as the seed reports, and stays within the
    tilt that the 1 m/s² acceleration makes when trusted fully (atan(1/9.81) = 5.8°);
    the literal reading (the whole state by the spline) diverges."""
    scn = scenarios.paper_sim(init_error_deg=init_error_deg)
    rec = scn.recording
    paper = run_c(scn, "paper")  # the C engine: the Python one's to 1e-10 (test_codegen.py)
    total = metrics.error_angles(paper.q, rec.q)[0]
    assert total[rec.t >= 1.0].max() < math.degrees(math.atan2(1.0, 9.81)) + 1.0
    spline = run_c(scn, preset("paper", prediction="spline"))
    assert metrics.summary(rec.t, spline.q, rec.q, scn.score_from)["rmse_total_deg"] > 30.0


@pytest.mark.parametrize("kind", ["mekf", "aekf"])
def test_ekfs_converge_without_acceleration(kind):
    """Started 90° off on paper-sim without inertial acceleration. Bound: 0.29°,
    the noise of a single accelerometer sample seen as tilt (σ_acc/|g| = 0.05/9.81
    rad) and of a single magnetometer sample (σ_mag = 0.005 rad): a filter that
    averages samples must beat one-sample TRIAD."""
    scn = scenarios.paper_sim(init_error_deg=90.0, accel=False)
    rec = scn.recording
    m = metrics.summary(rec.t, run_ekf(scn, kind).q, rec.q, scn.score_from)
    assert m["convergence_time_s"] is not None and m["convergence_time_s"] < 10.0
    assert m["rmse_total_deg"] < math.degrees(0.05 / 9.81)
    # Regression guard beside the physical bound: measured 2.5 s / 0.043° (MEKF) and
    # 2.0 s / 0.041° (AEKF); bounds +20 %.
    assert m["convergence_time_s"] <= {"mekf": 3.0, "aekf": 2.4}[kind]
    assert m["rmse_total_deg"] <= 0.052


def test_a_constant_accelerometer_offset_alone_is_a_tilt():
    """Non-weak acceleration: with the magnetometer for heading only, nothing tells
    a constant 2 m/s² offset on the accelerometer from a tilt, so the estimate
    settles at the tilt that explains it, atan(2/9.81) = 11.52°. With the full
    magnetometer vector the tilt is observed and the error is much smaller."""
    scn = scenarios.paper_exp(sine=0.0)
    rec = scn.recording
    mask = rec.t >= scn.score_from
    heading_only = run_c(scn, preset("scenarios", w_mag=0.0))
    incl = metrics.error_angles(heading_only.q, rec.q)[1][mask]
    assert np.mean(incl) == pytest.approx(math.degrees(math.atan2(2.0, 9.81)), abs=0.3)
    full = run_c(scn, "scenarios")
    # measured 5.81° against 11.49°: the full vector halves the tilt
    assert np.mean(metrics.error_angles(full.q, rec.q)[1][mask]) <= 0.55 * np.mean(incl)


def test_metrics_split_heading_and_inclination():
    from epahrs.symbolic import quaternion as quat

    ref = quat.from_euler(0.1, 0.2, 0.3)
    yaw = quat.product(quat.from_rotvec([0, 0, 0.2]), ref)  # about the vertical of N
    tilt = quat.product(quat.from_rotvec([0.1, 0, 0]), ref)  # about a horizontal axis
    total, incl, head = metrics.error_angles(np.vstack([yaw, tilt]), np.vstack([ref, ref]))
    assert np.allclose(total, np.degrees([0.2, 0.1])) and np.allclose(head, np.degrees([0.2, 0.0]))
    assert np.allclose(incl, np.degrees([0.0, 0.1]), atol=1e-9)
    t = np.arange(5.0)
    assert metrics.convergence_time(t, [9, 3, 1, 3, 1]) == 4.0
    assert metrics.convergence_time(t, [9, 1, 1, 1, 3]) is None
