"""Real data: readers and their errors, peers' conventions, the BROAD bench, `epahrs run`."""

import dataclasses
import os
import subprocess
import sys

import numpy as np
import pytest

from epahrs import preset
from epahrs.data.perturb import perturb
from epahrs.evaluation import bench, peers
from epahrs.data.log import Log
from epahrs.data.readers import broad_trials, read_broad, read_csv
from epahrs.models.default import model
from epahrs.engines.runs import report

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BROAD = os.environ.get("EPAHRS_BROAD", os.path.join(ROOT, "..", "shared", "data", "broad"))
TRIAL = os.path.join(BROAD, "02_undisturbed_slow_rotation_B.hdf5")
needs_data = pytest.mark.skipif(not os.path.isfile(TRIAL), reason=f"BROAD trials not found in {BROAD} "
                                                                     "(set EPAHRS_BROAD)")


def synthetic_log(n=400, rate=100.0):
    rng = np.random.default_rng(0)
    t = np.arange(n) / rate
    gyr = 0.01 * rng.standard_normal((n, 3))
    acc = np.tile([0.0, 0.0, 9.81], (n, 1)) + 0.02 * rng.standard_normal((n, 3))
    mag = np.tile([0.0, 20.0, -40.0], (n, 1)) + 0.1 * rng.standard_normal((n, 3))
    return Log("synthetic", t, gyr, acc, mag)


def write_csv(path, log, columns=None, order=None):
    cols = {"t": log.t, **{f"{s}_{a}": getattr(log, s)[:, i] for s in ("gyr", "acc", "mag") for i, a in enumerate("xyz")}}
    names = columns or list(cols)
    names = order or names
    np.savetxt(path, np.column_stack([cols[c] for c in names]), delimiter=",", header=",".join(names), comments="")


def test_csv_reader_any_column_order(tmp_path):
    log = synthetic_log()
    order = ["mag_z", "t", "acc_x", "gyr_y", "gyr_x", "acc_z", "mag_x", "gyr_z", "acc_y", "mag_y"]
    write_csv(tmp_path / "a.csv", log, order=order)
    back = read_csv(str(tmp_path / "a.csv"))
    assert np.allclose(back.gyr, log.gyr) and np.allclose(back.mag, log.mag) and np.allclose(back.t, log.t)


@pytest.mark.parametrize("corrupt,message", [
    (lambda log: setattr(log, "gyr", np.degrees(log.gyr) * 100), "looks like °/s"),
    (lambda log: setattr(log, "acc", log.acc / 9.81), "looks like g"),
    (lambda log: setattr(log, "t", log.t[::-1].copy()), "not increasing"),
    (lambda log: log.t.__setitem__(5, log.t[4]), "duplicated time at row 5"),  # refused with --strict-time
    (lambda log: setattr(log, "acc", np.full_like(log.acc, np.nan)), "acc channel is all NaN"),
    (lambda log: log.mag.__setitem__((slice(None), 2), np.nan), "mag axis z is all NaN"),
])
def test_csv_reader_refuses_bad_logs(tmp_path, corrupt, message):
    log = synthetic_log()
    corrupt(log)
    write_csv(tmp_path / "bad.csv", log)
    with pytest.raises(ValueError, match=message):
        read_csv(str(tmp_path / "bad.csv"), strict_time="duplicated" in message)


def test_csv_reader_names_missing_columns(tmp_path):
    log = synthetic_log()
    names = [c for c in ["t", "gyr_x", "gyr_y", "gyr_z", "acc_x", "acc_y", "acc_z", "mag_x", "mag_y"]]
    write_csv(tmp_path / "m.csv", log, columns=names)
    with pytest.raises(ValueError, match="missing column.*mag_z"):
        read_csv(str(tmp_path / "m.csv"))


@pytest.mark.parametrize("engine", ["python", "c"])
def test_batch_run_bridges_and_skips_isolated_bad_samples(engine):
    from epahrs.symbolic import kinematics

    log = synthetic_log()
    log.acc[100] = np.nan
    log.mag[200] = 0.0
    log.gyr[300] = np.inf
    x, signals, outcome = bench.run_ours(log, preset("default", frame="ENU"), engine=engine)
    b = signals["bias"]
    assert np.flatnonzero(outcome == 1).tolist() == [100, 200] and np.flatnonzero(outcome == 2).tolist() == [300]
    text = report(model, log, x, outcome)
    assert text.startswith("2 bridged by the gyro; 1 refused and skipped; the first, sample 100: acc is not finite"), text
    # bridged: the previous estimate turned by the bias-corrected gyro (eq. 9)
    expected = kinematics.step(x[99, :4], log.gyr[100] - b[99], log.t[100] - log.t[99])
    assert np.abs(x[100, :4] - expected).max() < 1e-12
    assert np.array_equal(x[300], x[299]) and np.all(np.isfinite(x))


@pytest.mark.parametrize("engine", ["python", "c"])
def test_a_log_whose_first_samples_cannot_start_starts_on_the_first_that_can(engine):
    """The first accelerometer reading missing, the second's magnetometer half missing:
    the run starts on sample 2, as the log from there does (the same estimates), and the
    two samples before are its start, skipped, and said so."""
    log = synthetic_log()
    log.acc[0] = np.nan
    log.mag[1, 2] = np.nan
    cfg = preset("default", frame="ENU")
    x, signals, outcome = bench.run_ours(log, cfg, engine=engine)
    later = Log(log.name, log.t[2:], log.gyr[2:], log.acc[2:], log.mag[2:], frame=log.frame)
    x2, _, outcome2 = bench.run_ours(later, cfg, engine=engine)
    assert np.array_equal(x[2:], x2) and np.array_equal(outcome[2:], outcome2)
    assert outcome[:2].tolist() == [2, 2] and np.array_equal(x[0], x[2]) and np.array_equal(x[1], x[2])
    assert signals["bias"].shape == (len(log), 3)
    text = report(model, log, x, outcome)
    assert text.startswith("2 refused and skipped; the first, sample 0: before sample 2, the first the run can start on"), text


@needs_data
@pytest.mark.parametrize("corrupt,message", [
    ("truncate", "cannot read as HDF5"),
    ("drop_mag", "missing imu_mag"),
    ("deg_s", "looks like °/s"),
])
def test_broad_reader_refuses_corrupted_copies(tmp_path, corrupt, message):
    import h5py

    path = tmp_path / "trial.hdf5"
    if corrupt == "truncate":
        raw = open(TRIAL, "rb").read()
        path.write_bytes(raw[: len(raw) // 3])
    else:
        with h5py.File(TRIAL, "r") as src, h5py.File(path, "w") as dst:
            for key in src:
                if corrupt == "drop_mag" and key == "imu_mag":
                    continue
                values = np.asarray(src[key])
                dst[key] = np.degrees(values) if (corrupt == "deg_s" and key == "imu_gyr") else values
            for k, v in src.attrs.items():
                dst.attrs[k] = v
    with pytest.raises(ValueError, match=message):
        read_broad(str(path))


@needs_data
def test_peer_conventions():
    """Each peer, converted, is as close to the reference on trial 02's first 15,000
    samples (52 s: the rest before the movement and its first 12 s; the ahrs package's
    filters run in Python) as measured (VQF 0.669°, Fusion 1.200°, Madgwick 1.084°,
    Mahony 1.156°) plus 15 %; a frame error of a degree in the conversion fails, and
    left in its own frame a peer is 90° off."""
    whole = read_broad(TRIAL)
    log = dataclasses.replace(whole, **{f: getattr(whole, f)[:15000] for f in ("t", "gyr", "acc", "mag", "q_ref",
                                                                                "movement", "pos")})
    measured = {"vqf": 0.669, "fusion": 1.200, "madgwick": 1.084, "mahony": 1.156}
    assert set(measured) == set(peers.PEERS) and log.movement.sum() > 3000
    for name in peers.PEERS:
        q = peers.run_peer(name, log)
        assert bench.score(log, q)["total_rmse_deg"] <= 1.15 * measured[name], name
    raw = np.asarray(__import__("ahrs").filters.Madgwick(gyr=log.gyr, acc=log.acc, mag=log.mag,
                                                         frequency=log.rate).Q)
    assert bench.score(log, raw)["total_rmse_deg"] > 45.0


@needs_data
def test_bench_reports_the_calibrations_harm_per_trial():
    """With the calibration on (``--param mag_cal=true``) ``bench`` gives per trial its
    total over that of the same row with it off, each run scored on its own; with the
    default preset (calibration off) there is nothing to report. Trial 07 with a magnet
    beside its path (``dipole:0.3``): measured 1.297x, the worst harm of the calibration
    on the 80 cases of ``--perturb magnetic`` (docs/benchmarks.md)."""
    log = read_broad(os.path.join(BROAD, "07_undisturbed_fast_rotation_B.hdf5"))
    res = bench.bench([log], ["epahrs"], changes={"mag_cal": True}, perturbation="dipole:0.3")
    case = perturb(log, "dipole:0.3")
    on, off = (bench.score(case, bench.estimate("epahrs", case, changes={"mag_cal": cal}))["total_rmse_deg"]
               for cal in (True, False))
    ratio = res["harm"]["epahrs"][log.name]
    assert ratio == pytest.approx(on / off, rel=1e-12) and 1.2 <= ratio <= 1.4
    assert f"worst {ratio:.3f} ({log.name})" in bench.format_bench(res)
    assert bench.bench([log], ["epahrs"])["harm"] == {}


@needs_data
def test_one_trial_end_to_end_and_run_equals_bench(tmp_path):
    """`epahrs run` on trial 02, scored by the metric, equals what `bench` reports;
    regression bound from the measured figure (1.15°, docs/benchmarks.md) plus 10 %."""
    res = bench.bench([read_broad(TRIAL)], ["epahrs", "vqf"])
    fig = res["trials"]["02_undisturbed_slow_rotation_B"]["epahrs"]
    assert fig["total_rmse_deg"] <= 1.1 * 1.15
    out = tmp_path / "est.csv"
    run = subprocess.run([sys.executable, "-m", "epahrs.cli", "run", "--input", TRIAL, "--output", str(out)],
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    est = np.loadtxt(out, delimiter=",", skiprows=1)
    assert est.shape == (len(read_broad(TRIAL)), 21)
    again = bench.score(read_broad(TRIAL), est[:, 1:5])
    assert again["total_rmse_deg"] == pytest.approx(fig["total_rmse_deg"], abs=1e-6)
    assert f"total {fig['total_rmse_deg']:.3f}°" in run.stdout


#: Regression guard: each BROAD trial's total RMSE (default preset, C double), measured
#: on this commit's code at the README's two rates (``epahrs bench --data DIR
#: [--resample 6]``). A trial may not get worse by more than :data:`TRIAL_MARGIN`: a
#: change that costs one trial 20 % fails, although it moves the mean by only 1-3 %.
#: With the magnetometer's online calibration on (issues 21 and 22) trial 31, the
#: stationary magnet, measured 3.2834° and trial 02 1.0286°; the calibration is off in the
#: default preset since issue 35 (it harmed the disturbed logs the team cannot see,
#: docs/benchmarks.md, "Calibration that does no harm"), and these are the figures
#: without it (``--param mag_cal=false`` before).
TRIAL_TOTALS = {
    1: {"02": 1.1475, "07": 1.7500, "11": 1.2417, "16": 1.0635, "25": 1.5989, "27": 6.9372, "31": 2.9244,
        "33": 1.1359},
    6: {"02": 1.1699, "07": 1.9664, "11": 1.2479, "16": 0.9967, "25": 1.4318, "27": 7.1381, "31": 2.1582,
        "33": 1.3146},
}
TRIAL_MARGIN = 0.05
ALL_TRIALS = all(os.path.isfile(os.path.join(BROAD, f"{n}.hdf5")) for n in (
    "02_undisturbed_slow_rotation_B", "07_undisturbed_fast_rotation_B", "11_undisturbed_slow_translation_B",
    "16_undisturbed_fast_translation_B", "25_disturbed_tapping_B", "27_disturbed_phone_vibration_B",
    "31_disturbed_stationary_magnet_D", "33_disturbed_attached_magnet_2cm"))


def readme_broad_figures():
    """``{row: (figure at 285.7 Hz, figure at 47.6 Hz)}`` of the README's first table,
    for the rows of epahrs and VQF."""
    out = {}
    for line in open(os.path.join(ROOT, "README.md"), encoding="utf-8"):
        cells = [c.strip().strip("*").rstrip("°") for c in line.split("|")[1:-1]]
        if len(cells) == 5 and cells[0].startswith(("epahrs", "VQF")):
            out[cells[0].split()[0].strip("*")] = (float(cells[1]), float(cells[2]))
    return out


@pytest.mark.skipif(not ALL_TRIALS, reason=f"the 8 BROAD trials not found in {BROAD} (set EPAHRS_BROAD)")
@pytest.mark.parametrize("resample", [1, 6])
def test_broad_figures_of_the_readme(resample):
    """The 8-trial means of epahrs and VQF are the README's figures (to their two
    decimals), and no trial is worse than :data:`TRIAL_TOTALS` by more than 5 %."""
    logs = [read_broad(p) for p in broad_trials(BROAD)]
    res = bench.bench(logs, ["epahrs", "vqf"], resample=resample)
    for trial, row in res["trials"].items():
        bound = (1 + TRIAL_MARGIN) * TRIAL_TOTALS[resample][trial[:2]]
        assert row["epahrs"]["total_rmse_deg"] <= bound, (trial, row["epahrs"]["total_rmse_deg"], bound)
    readme = readme_broad_figures()
    column = {1: 0, 6: 1}[resample]
    for name, row in (("epahrs", "epahrs"), ("vqf", "VQF")):
        mean = res["groups"]["all"][name]["total_rmse_deg"]
        assert abs(mean - readme[row][column]) <= 0.005, (name, mean, readme[row][column])


def test_run_cli_errors_are_one_line(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("t,gyr_x\n0,0\n")
    res = subprocess.run([sys.executable, "-m", "epahrs.cli", "run", "--input", str(bad), "--output",
                          str(tmp_path / "o.csv")], capture_output=True, text=True)
    assert res.returncode == 2 and "missing column" in res.stderr and "Traceback" not in res.stderr
    assert not (tmp_path / "o.csv").exists()


XIO_HEADER = ("Time (s),Gyroscope X (deg/s),Gyroscope Y (deg/s),Gyroscope Z (deg/s),Accelerometer X (g),"
              "Accelerometer Y (g),Accelerometer Z (g),Magnetometer X (uT),Magnetometer Y (uT),Magnetometer Z (uT)")


def write_xio(path, log):
    """``log`` as x-io's CSV export writes one (°/s, g, µT), Fusion's sample log format."""
    cols = np.column_stack([log.t, np.degrees(log.gyr), log.acc / 9.80665, log.mag])
    np.savetxt(path, cols, delimiter=",", header=XIO_HEADER, comments="", fmt="%.9g")


def test_vendor_csv_with_units_in_the_header(tmp_path):
    log = synthetic_log()
    write_xio(tmp_path / "xio.csv", log)
    back = read_csv(str(tmp_path / "xio.csv"))
    assert np.allclose(back.gyr, log.gyr, atol=1e-9) and np.allclose(back.acc, log.acc, atol=1e-7)
    assert np.allclose(back.mag, log.mag) and np.allclose(back.t, log.t)


def test_columns_and_units_name_what_the_header_does_not(tmp_path):
    log = synthetic_log()
    names = "ms,GX,GY,GZ,AX,AY,AZ,MX,MY,MZ"
    cols = np.column_stack([log.t * 1e3, np.degrees(log.gyr), log.acc / 9.80665, log.mag])
    np.savetxt(tmp_path / "own.csv", cols, delimiter=",", header=names, comments="", fmt="%.9g")
    with pytest.raises(ValueError, match="missing column.*--columns"):
        read_csv(str(tmp_path / "own.csv"))
    mapping = {"t": "ms", **{f"{s}_{a}": f"{s[0].upper()}{a.upper()}" for s in ("gyr", "acc", "mag") for a in "xyz"}}
    back = read_csv(str(tmp_path / "own.csv"), columns=mapping, units={"t": "ms", "gyr": "deg/s", "acc": "g"})
    assert np.allclose(back.gyr, log.gyr, atol=1e-9) and np.allclose(back.t, log.t)


def test_unknown_units_are_refused_by_name(tmp_path):
    log = synthetic_log()
    write_xio(tmp_path / "bad.csv", log)
    text = (tmp_path / "bad.csv").read_text().replace("Gyroscope Y (deg/s)", "Gyroscope Y (furlong/s)", 1)
    text = text.replace("(deg/s)", "(furlong/s)")
    (tmp_path / "bad.csv").write_text(text)
    with pytest.raises(ValueError, match=r"unknown unit 'furlong/s' for gyr"):
        read_csv(str(tmp_path / "bad.csv"))
    with pytest.raises(ValueError, match=r"unknown unit 'parsec' for acc \(--units\)"):
        read_csv(str(tmp_path / "bad.csv"), units={"gyr": "deg/s", "acc": "parsec"})
    write_xio(tmp_path / "mixed.csv", log)
    text = (tmp_path / "mixed.csv").read_text().replace("Gyroscope Y (deg/s)", "Gyroscope Y (rad/s)", 1)
    (tmp_path / "mixed.csv").write_text(text)
    with pytest.raises(ValueError, match="give gyr in different units"):
        read_csv(str(tmp_path / "mixed.csv"))


def test_run_reads_a_vendor_csv_as_it_is(tmp_path):
    """`epahrs run` on an x-io export, not rewritten: the same estimates as on the same
    samples in the project's own CSV format."""
    log = synthetic_log()
    write_xio(tmp_path / "xio.csv", log)
    write_csv(tmp_path / "own.csv", read_csv(str(tmp_path / "xio.csv")))
    for name, extra in (("xio", ["--plot", "plots"]), ("own", [])):
        res = subprocess.run([sys.executable, "-m", "epahrs.cli", "run", "--input", f"{name}.csv", *extra],
                             cwd=tmp_path, capture_output=True, text=True)
        assert res.returncode == 0, res.stderr
    xio, own = (np.loadtxt(tmp_path / f"{n}.est.csv", delimiter=",", skiprows=1) for n in ("xio", "own"))
    assert xio.shape == (len(log), 21) and np.abs(xio - own).max() < 1e-6
    png = (tmp_path / "plots" / "xio.png").read_bytes()  # roll, pitch, yaw and the bias
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20000
