"""Real data: readers and their errors, peers' conventions, the BROAD bench, `epahrs run`."""

import os
import subprocess
import sys

import numpy as np
import pytest

from epahrs import preset
from epahrs.evaluation import bench, peers
from epahrs.evaluation.data import Log, read_broad, read_csv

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
    (lambda log: log.t.__setitem__(5, log.t[4]), "duplicated time at row 5"),
    (lambda log: setattr(log, "mag", np.full_like(log.mag, np.nan)), "mag channel is all NaN"),
])
def test_csv_reader_refuses_bad_logs(tmp_path, corrupt, message):
    log = synthetic_log()
    corrupt(log)
    write_csv(tmp_path / "bad.csv", log)
    with pytest.raises(ValueError, match=message):
        read_csv(str(tmp_path / "bad.csv"))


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
    x, b, report = bench.run_ours(log, preset("default", frame="ENU"), engine=engine)
    assert report.bridged == [100, 200] and report.skipped == [300]
    assert "2 bridged by the gyro (first: 100, 200)" in str(report) and "1 skipped" in str(report)
    # bridged: the previous estimate turned by the bias-corrected gyro (eq. 9)
    expected = kinematics.step(x[99, :4], log.gyr[100] - b[99], log.t[100] - log.t[99])
    assert np.abs(x[100, :4] - expected).max() < 1e-12
    assert np.array_equal(x[300], x[299]) and np.all(np.isfinite(x))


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
    """Each peer, converted, is within a few degrees of the reference on trial 02;
    left in its own frame it would be 90-180° off."""
    log = read_broad(TRIAL)
    for name in peers.PEERS:
        q = peers.run_peer(name, log)
        assert bench.score(log, q)["total_rmse_deg"] < 3.0, name
    raw = np.asarray(__import__("ahrs").filters.Madgwick(gyr=log.gyr, acc=log.acc, mag=log.mag,
                                                         frequency=log.rate).Q)
    assert bench.score(log, raw)["total_rmse_deg"] > 45.0


@needs_data
def test_one_trial_end_to_end_and_run_equals_bench(tmp_path):
    """`epahrs run` on trial 02, scored by the metric, equals what `bench` reports;
    regression bound from the measured figure (1.16°, docs/benchmarks.md) plus 10 %."""
    res = bench.bench([read_broad(TRIAL)], ["epahrs", "vqf"])
    fig = res["trials"]["02_undisturbed_slow_rotation_B"]["epahrs"]
    assert fig["total_rmse_deg"] <= 1.1 * 1.16
    out = tmp_path / "est.csv"
    run = subprocess.run([sys.executable, "-m", "epahrs.cli", "run", "--input", TRIAL, "--output", str(out)],
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    est = np.loadtxt(out, delimiter=",", skiprows=1)
    assert est.shape == (len(read_broad(TRIAL)), 11)
    again = bench.score(read_broad(TRIAL), est[:, 1:5])
    assert again["total_rmse_deg"] == pytest.approx(fig["total_rmse_deg"], abs=1e-6)
    assert f"total {fig['total_rmse_deg']:.3f}°" in run.stdout


def test_run_cli_errors_are_one_line(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("t,gyr_x\n0,0\n")
    res = subprocess.run([sys.executable, "-m", "epahrs.cli", "run", "--input", str(bad), "--output",
                          str(tmp_path / "o.csv")], capture_output=True, text=True)
    assert res.returncode == 2 and "missing column" in res.stderr and "Traceback" not in res.stderr
    assert not (tmp_path / "o.csv").exists()
