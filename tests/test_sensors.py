"""Sensors as they come (DESIGN §13): a sample without a magnetometer reading (``mag``
``None`` in Python, ``NULL`` in C, three NaN in a log), a magnetometer slower than the
IMU, none at all (6D), and logs without magnetometer columns or topic."""

import math
import zlib

import numpy as np
import pytest

from epahrs import Estimator, preset
from epahrs.data.log import Log
from epahrs.data import readers
from epahrs.evaluation import metrics
from epahrs.data.perturb import ATTACH_MARGIN, ATTACH_RAMP, DIPOLE_DISTANCE, MAGNETIC_CASES, perturb, perturbation_cases
from epahrs.evaluation.methods import make_ours
from epahrs.data.simulator import Noise, simulate
from epahrs.symbolic import quaternion as quat
from epahrs.engines.runs import run_started
from test_batch import PerSample
from test_cli import run_cli, synthetic_trial
from test_rosbag import write_imu_bag

GYR, DT = np.array([0.01, -0.02, 0.03]), 0.01


def _turning(seconds=30.0, rate=100.0, seed=1):
    """A simulated turning motion (NED, dip 60°) with gyro bias and noise."""
    def omega(t):
        return np.array([0.3 * math.sin(0.4 * t), 0.25 * math.cos(0.25 * t), 0.4 * math.sin(0.15 * t)])

    return simulate(omega, lambda t: np.zeros(3), seconds, rate, q0=quat.from_euler(0.2, -0.1, 0.5),
                    noise=Noise(bias0=(0.0, 0.0, 0.0)), seed=seed)


def _update_with_mag_null(est, gyr, acc, dt):
    """``epahrs_update`` with ``mag`` NULL (the 9D kernels at ``mag_ok`` 0), where the
    ctypes driver's ``update(..., None)`` calls ``epahrs_update_imu``."""
    est._check(est._fn("update")(est.state, est.c_config, est._vec(gyr, 3), est._vec(acc, 3), None,
                                 est.c_real(dt)), "update")
    return est.estimate


@pytest.mark.parametrize("pattern", ["every 7th", "none after 200"])
def test_c_without_a_magnetometer_equals_python(pattern):
    """``update(..., mag=None)`` in Python (the model's Functions at ``mag_ok`` 0),
    ``epahrs_update_imu`` in C (its kernels written for that case) and ``epahrs_update``
    with ``mag == NULL`` (the 9D kernels): the same estimates to 1e-12 (double), the
    magnetometer at every 7th sample or stopping after 200."""
    rec = _turning(8.0)
    cfg = preset("default", frame="NED")
    py = Estimator(cfg).init(acc=rec.acc[0], mag=rec.mag[0])
    c = make_ours(cfg, "c", "double").init(acc=rec.acc[0], mag=rec.mag[0])
    nine = make_ours(cfg, "c", "double").init(acc=rec.acc[0], mag=rec.mag[0])
    worst = worst_nine = 0.0
    for k in range(1, len(rec.t)):
        keep = k % 7 == 0 if pattern == "every 7th" else k <= 200
        mag = rec.mag[k] if keep else None
        x_py = py.update(rec.gyr[k], rec.acc[k], mag, rec.dt)
        x_imu = c.update(rec.gyr[k], rec.acc[k], mag, rec.dt)
        x_nine = nine.update(rec.gyr[k], rec.acc[k], mag, rec.dt) if keep else \
            _update_with_mag_null(nine, rec.gyr[k], rec.acc[k], rec.dt)
        worst = max(worst, float(np.abs(x_py - x_imu).max()))
        worst_nine = max(worst_nine, float(np.abs(x_py - x_nine).max()))
        assert np.abs(py.signal("head_w") - c.signal("head_w")).max() <= 1e-12 * max(1.0, py.signal("head_w")[0])
        assert np.abs(np.array(c.state.s[:]) - np.array(nine.state.s[:])).max() <= 1e-12 * max(
            1.0, np.abs(np.array(nine.state.s[:])).max())
    print(f"{pattern}: C vs Python {worst:.1e} (update_imu), {worst_nine:.1e} (update, mag NULL)")
    assert worst <= 1e-12 and worst_nine <= 1e-12


def test_a_start_without_a_magnetometer_is_level_at_heading_zero():
    """``init(acc)`` (``mag`` NULL): the tilt from the accelerometer, heading zero (VQF's
    6D start), in C and Python alike; the field along N's x axis."""
    q_true = quat.from_euler(0.3, -0.2, 1.1)
    for frame in ("NED", "ENU"):
        cfg = preset("default", frame=frame)
        acc = quat.rotate_to_body(q_true, -cfg.gravity())
        py, c = Estimator(cfg).init(acc=acc), make_ours(cfg, "c", "double").init(acc=acc)
        roll, pitch, yaw = quat.to_euler(py.quaternion)
        _, incl, _ = metrics.error_angles(py.quaternion[None], q_true[None])
        assert incl[0] <= 1e-9 and abs(yaw) <= 1e-9
        assert np.abs(py.quaternion - c.quaternion).max() <= 1e-15 and np.allclose(py.h, [1, 0, 0])


def test_6d_keeps_the_tilt_and_the_gyro_heading():
    """No magnetometer at all on a simulated turning motion (30 s, no gyro bias): the
    inclination as good as with one (measured 0.0703° RMS in both), and the heading the
    gyro's integral from the start (it keeps the start's heading error, here none:
    measured 0.051° RMS, 0.042° in 9D)."""
    rec = _turning()
    cfg = preset("default", frame="NED")
    out = {}
    for mode in ("9D", "6D"):
        est = make_ours(cfg, "c", "double").init(q=rec.q[0], h=rec.h)
        mags = rec.mag if mode == "9D" else np.full_like(rec.mag, np.nan)
        x, _, outcome = run_started(est, rec.t, rec.gyr, rec.acc, mags)
        assert not outcome.any()
        _, incl, head = metrics.error_angles(x[:, :4], rec.q)
        out[mode] = (float(np.sqrt(np.mean(incl[100:] ** 2))), float(np.sqrt(np.mean(head[100:] ** 2))))
    print(out)
    assert out["6D"][0] <= 1.01 * out["9D"][0]
    assert out["6D"][1] <= 0.1


def test_nan_rows_in_a_log_are_samples_without_a_magnetometer():
    """In a log, three NaN are a sample without a magnetometer (updated, not bridged);
    a partly NaN row is refused by name and bridged by the gyro. The C batch entry point
    and per-sample Python calls agree bit for bit."""
    rec = _turning(6.0)
    mag = rec.mag.copy()
    mag[np.arange(len(mag)) % 5 != 0] = np.nan
    mag[333] = [np.nan, 1.0, 0.0]
    cfg = preset("default", frame="NED")
    ests = [make_ours(cfg, "c", "double").init(acc=rec.acc[0], mag=mag[0]) for _ in range(2)]
    x_c, _, out_c = run_started(ests[0], rec.t, rec.gyr, rec.acc, mag)
    x_p, _, out_p = run_started(PerSample(ests[1]), rec.t, rec.gyr, rec.acc, mag)
    assert np.flatnonzero(out_c).tolist() == np.flatnonzero(out_p).tolist() == [333]
    assert out_c[333] == 1 and np.array_equal(x_c, x_p)
    with pytest.raises(ValueError, match="sample 0: mag is not finite"):
        Estimator(cfg).init(acc=rec.acc[0], mag=rec.mag[0]).update(rec.gyr[1], rec.acc[1], mag[333], DT)


def test_perturbations_of_a_trial():
    """``--perturb``: no magnetometer, every M-th sample, a hard-iron offset of FRAC of
    the median field norm in a direction fixed by the trial's name."""
    rng = np.random.default_rng(0)
    log = Log("02_trial", np.arange(100) * 0.01, rng.normal(size=(100, 3)), rng.normal(size=(100, 3)) + 9,
                   rng.normal(size=(100, 3)) + [20, 0, -40])
    assert np.isnan(perturb(log, "nomag").mag).all()
    every = perturb(log, "magrate:10").mag
    assert np.flatnonzero(~np.isnan(every[:, 0])).tolist() == list(range(0, 100, 10))
    assert np.array_equal(every[::10], log.mag[::10])
    offset = perturb(log, "hardiron:0.5").mag - log.mag
    norm = np.median(np.linalg.norm(log.mag, axis=1))
    assert np.allclose(offset, offset[0]) and np.linalg.norm(offset[0]) == pytest.approx(0.5 * norm, rel=1e-12)
    assert np.array_equal(perturb(log, "hardiron:0.5").mag, perturb(log, "hardiron:0.5").mag)
    other = perturb(Log("07_other", log.t, log.gyr, log.acc, log.mag), "hardiron:0.5").mag - log.mag
    assert not np.allclose(other[0], offset[0])
    for bad in ("nomag:2", "magrate:0", "magrate:x", "hardiron:-1", "hardiron:nan", "softiron:1"):
        with pytest.raises(ValueError, match="--perturb"):
            perturb(log, bad)


def test_a_csv_without_magnetometer_columns_runs_as_6d(tmp_path):
    """A CSV with only t, gyro and accelerometer runs with no flag, as 6D; ``--no-mag``
    on a full log gives the same estimates."""
    synthetic_trial(tmp_path / "trial.hdf5")
    log = readers.read_broad(str(tmp_path / "trial.hdf5"))
    names = ["t"] + [f"{s}_{a}" for s in ("gyr", "acc") for a in "xyz"]
    np.savetxt(tmp_path / "imu.csv", np.column_stack([log.t, log.gyr, log.acc]), delimiter=",",
               header=",".join(names), comments="")
    res = run_cli("run", "--input", "imu.csv", "--output", "six.csv", cwd=tmp_path)
    assert res.returncode == 0, res.stderr[-2000:]
    assert "6D (no magnetometer)" in res.stdout
    full = run_cli("run", "--input", "trial.hdf5", "--no-mag", "--output", "nomag.csv", cwd=tmp_path)
    assert full.returncode == 0, full.stderr[-2000:]
    six, nomag = (np.loadtxt(tmp_path / n, delimiter=",", skiprows=1) for n in ("six.csv", "nomag.csv"))
    assert np.abs(six[:, 1:5] - nomag[:, 1:5]).max() <= 1e-9  # the CSV's 10 digits
    _, incl, _ = metrics.error_angles(six[:, 1:5], log.q_ref)
    assert float(np.sqrt(np.mean(incl ** 2))) <= 0.1  # noise-free: the tilt from the accelerometer


def test_a_ros2_bag_without_a_magnetometer_topic_runs_as_6d(tmp_path):
    t, gyr, acc, mag, q = write_imu_bag(str(tmp_path / "imu"), ros1=False, mag_every=0)
    res = run_cli("run", "--input", "imu", "--output", "est.csv", cwd=tmp_path)
    assert res.returncode == 0, res.stderr[-2000:]
    assert "6D (no magnetometer)" in res.stdout
    est = np.loadtxt(tmp_path / "est.csv", delimiter=",", skiprows=1)
    _, incl, _ = metrics.error_angles(est[:, 1:5], q)
    assert float(np.abs(incl).max()) <= 0.05  # noise-free and still


def test_a_magnetometer_that_starts_late_sets_the_references():
    """A log that starts without a magnetometer (6D start: the field along N's x axis,
    dip 0) and has one from 2 s on: the first reading sets the reference norm and dip
    (measured −0.864, the simulated dip of 60°'s −0.866), so the gates pass the readings
    and the heading converges from the start's 28.6° error to 0.74° after 60 s."""
    rec = _turning(60.0)
    mags = rec.mag.copy()
    mags[:200] = np.nan
    est = make_ours(preset("default", frame="NED"), "c", "double").init(acc=rec.acc[0])
    x, sig, outcome = run_started(est, rec.t, rec.gyr, rec.acc, mags, signals=("mag_dip", "mag_norm"))
    _, _, head = metrics.error_angles(x[:, :4], rec.q)
    print(f"dip {sig['mag_dip'][-1, 0]:.4f}, norm {sig['mag_norm'][-1, 0]:.4f}, heading {head[0]:.1f}° → {head[-1]:.2f}°")
    assert sig["mag_dip"][-1, 0] == pytest.approx(-math.sin(math.radians(60.0)), abs=0.01)
    assert sig["mag_norm"][-1, 0] == pytest.approx(1.0, abs=0.01)
    assert head[0] > 25.0 and head[-1] <= 1.0


def _moving_log(n=400, seed=4):
    """A log that moves and turns: positions (m) and attitudes at random, a steady field."""
    rng = np.random.default_rng(seed)
    pos = np.cumsum(rng.normal(scale=0.01, size=(n, 3)), axis=0)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    mag = np.array([quat.rotate_to_body(qi, [0.0, 20.0, -40.0]) for qi in q])
    movement = np.zeros(n, bool)
    movement[100:300] = True
    return Log("16_trial", np.arange(n) * 0.05, rng.normal(size=(n, 3)), rng.normal(size=(n, 3)) + 9, mag,
                    q, movement, pos=pos)


def test_the_dipole_is_the_gradient_of_its_potential():
    """``dipole``: the field of a magnet fixed in N, ``(3(m·r̂)r̂ − m)/r³``, is ``−∇(m·r/r³)``:
    against central differences of the potential (step 1e-6 m), turned into the body frame
    by ``quaternion.rotate_to_body``, at the distance from the centre of the movement's
    positions that the case says, its largest norm S times the median field norm
    (measured 6.9e-11 of its peak)."""
    log = _moving_log()
    rng = np.random.default_rng(zlib.crc32(log.name.encode()) + 1)
    moment = rng.normal(size=3)
    moment /= np.linalg.norm(moment)
    azimuth = rng.uniform(0, 2 * np.pi)
    centre = log.pos[log.movement].mean(axis=0)
    where = centre + DIPOLE_DISTANCE * np.array([np.cos(azimuth), np.sin(azimuth), 0.0])

    def potential(p):
        r = p - where
        return moment @ r / np.linalg.norm(r) ** 3

    h = 1e-6
    field_n = np.array([[-(potential(p + h * e) - potential(p - h * e)) / (2 * h) for e in np.eye(3)]
                        for p in log.pos])
    field_b = np.array([quat.rotate_to_body(q, f) for q, f in zip(log.q_ref, field_n)])
    level = 2.0 * np.median(np.linalg.norm(log.mag, axis=1))
    expected = level * field_b / np.linalg.norm(field_b, axis=1).max()
    added = perturb(log, "dipole:2").mag - log.mag
    err = np.abs(added - expected).max() / level
    print(f"dipole against the potential's gradient: {err:.1e} of its peak")
    assert err <= 1e-9
    assert np.linalg.norm(added, axis=1).max() == pytest.approx(level, rel=1e-12)


def test_an_attached_magnet_is_a_field_fixed_in_the_body_from_before_to_after_the_movement():
    """``attach``: a constant body-frame field of S times the median norm, on from 5 s
    before the first movement sample to 5 s after the last (0.5 s ramps), nothing
    outside; joined with ``+`` to a dipole, the two fields add."""
    log = _moving_log()
    added = perturb(log, "attach:0.5").mag - log.mag
    on = (log.t >= log.t[100] - ATTACH_MARGIN + ATTACH_RAMP) & (log.t <= log.t[299] + ATTACH_MARGIN)
    level = 0.5 * np.median(np.linalg.norm(log.mag, axis=1))
    assert np.allclose(added[on], added[on][0], rtol=0, atol=1e-12)
    assert np.linalg.norm(added[on][0]) == pytest.approx(level, rel=1e-12)
    off = (log.t <= log.t[100] - ATTACH_MARGIN) | (log.t >= log.t[299] + ATTACH_MARGIN + ATTACH_RAMP)
    assert off.any() and not np.any(added[off])
    both = perturb(log, "dipole:1+attach:0.5").mag
    assert np.allclose(both - log.mag, (perturb(log, "dipole:1").mag - log.mag) + added, rtol=0, atol=1e-12)
    for bad in ("dipole:-1", "attach:x", "attach:1+", "dipole"):
        with pytest.raises(ValueError, match="--perturb"):
            perturb(log, bad)
    with pytest.raises(ValueError, match="opt_pos"):
        perturb(Log("x", log.t, log.gyr, log.acc, log.mag, log.q_ref, log.movement), "dipole:1")
    assert perturbation_cases("magnetic,hardiron:0.5") == list(MAGNETIC_CASES) + ["hardiron:0.5"]
