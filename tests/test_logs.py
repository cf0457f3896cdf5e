"""Logs as they are recorded (docs/logs.md): repeated stamps, stamps that go back, gaps."""

import math
import os
import select
import subprocess
import sys

import numpy as np
import pytest

from epahrs.data.log import Log, TimeReport, check_log, tidy_time
from epahrs.data import simulator
from epahrs.data.readers import broad_trials, read_broad, read_csv, read_log
from epahrs.data.simulator import Noise, dcms, simulate
from epahrs.engines.runs import run_log
from epahrs.evaluation import bench, metrics
from epahrs.models.default import model
from epahrs.symbolic import quaternion as quat
from test_bench import BROAD, needs_data
from test_cli import run_cli

HEADER = "t,gyr_x,gyr_y,gyr_z,acc_x,acc_y,acc_z,mag_x,mag_y,mag_z"


def _motion(seconds=20.0, rate=100.0, seed=5):
    """A still start, then turning (ENU, noise, no bias): the truth and its readings."""
    def omega(t):
        return np.zeros(3) if t < 3 else np.array([0.3 * math.sin(0.4 * t), 0.25 * math.cos(0.25 * t),
                                                   0.4 * math.sin(0.15 * t)])

    return simulate(omega, lambda t: np.zeros(3), seconds, rate, q0=quat.from_euler(0.2, -0.1, 0.5),
                    noise=Noise(bias0=(0.0, 0.0, 0.0)), frame="ENU", seed=seed)


def _write(path, rows):
    np.savetxt(path, rows, delimiter=",", header=HEADER, comments="", fmt="%.10g")
    return path


def _messy(rec, rng):
    """``rec``'s rows as a logger writes them: 5 rows written twice, 4 rows followed by a
    second reading at the same stamp (the same instant, its own noise), 2 rows re-sent
    late (their stamps go back) and 2 gaps of 0.11 s (10 rows lost). Returns the rows and
    the counts of each."""
    rows = np.column_stack([rec.t, rec.gyr, rec.acc, rec.mag])
    out, fused, identical, back = [], 0, 0, 0
    twice, again, late = {310, 520, 777, 1200, 1641}, {400, 901, 1333, 1777}, {650, 1500}
    lost = set(range(700, 710)) | set(range(1100, 1110))
    for k, row in enumerate(rows):
        if k in lost:
            continue
        out.append(row)
        if k in twice:
            out.append(row.copy())
            identical += 1
        if k in again:
            to_body = dcms(rec.q[k:k + 1])[0]  # the same instant, the readings' own noise
            out.append(np.concatenate([[rec.t[k]], rec.omega[k] + 0.003 * rng.standard_normal(3),
                                       to_body @ -rec.g + 0.05 * rng.standard_normal(3),
                                       to_body @ rec.h + 0.005 * rng.standard_normal(3)]))
            fused += 1
        if k in late:
            out.append(rows[k - 3].copy())
            back += 1
    return np.array(out), fused, identical, back


def test_stamps_as_they_come_are_tidied_and_counted():
    """`tidy_time` on a log with each case: the counts, the stamps increasing, the copies
    dropped, the fused sample's readings the means of its rows (a magnetometer reading
    from the rows that have one), the references of its last row."""
    t = np.array([0.0, 0.01, 0.01, 0.02, 0.02, 0.015, 0.03, 0.2, 0.21])
    gyr = np.arange(27.0).reshape(9, 3)
    gyr[2] = gyr[1]  # row 2 repeats row 1 exactly
    acc = gyr + 9.0
    mag = gyr + 1.0
    mag[4] = np.nan  # the second row at 0.02 has no magnetometer reading
    q_ref = np.tile([1.0, 0.0, 0.0, 0.0], (9, 1))
    q_ref[4] = [0.0, 1.0, 0.0, 0.0]
    movement = np.ones(9, bool)
    movement[3] = False  # the first row at 0.02
    log = Log("x", t, gyr, acc.copy(), mag, q_ref=q_ref, movement=movement)
    out = tidy_time(log)
    assert out.time_report == TimeReport(fused=1, identical=1, back=1, gaps=1, longest_gap=pytest.approx(0.17),
                                         gap_threshold=pytest.approx(0.05))
    assert out.t.tolist() == [0.0, 0.01, 0.02, 0.03, 0.2, 0.21]
    assert out.gyr[1].tolist() == gyr[1].tolist() and out.gyr[2].tolist() == ((gyr[3] + gyr[4]) / 2).tolist()
    assert out.acc[2].tolist() == ((acc[3] + acc[4]) / 2).tolist() and out.mag[2].tolist() == mag[3].tolist()
    assert out.q_ref[2].tolist() == [0.0, 1.0, 0.0, 0.0] and bool(out.movement[2]) is True
    assert out.gyr[3].tolist() == gyr[6].tolist()  # the row going back is gone
    assert np.isnan(log.mag[4]).all() and log.t[5] == 0.015  # the log read is not changed
    with pytest.raises(ValueError, match="duplicated time at row 2"):
        check_log(log, strict_time=True)


def test_a_log_as_a_logger_writes_it_runs_as_the_clean_one(tmp_path):
    """Repeated stamps (copies and new readings), stamps going back and gaps: `run` takes
    the log with no flag and says what it did; the estimates at the clean log's stamps
    are within 0.05° RMS of the clean log's (measured 0.032°, nearly all the gaps': 0.051°
    with the gyro reading after a gap taken for the whole gap, not the trapezoid of the
    readings at both ends; the fused readings' own noise 0.0011°); `--strict-time`
    refuses it as before."""
    rec = _motion()
    rows, fused, identical, back = _messy(rec, np.random.default_rng(2))
    _write(tmp_path / "clean.csv", np.column_stack([rec.t, rec.gyr, rec.acc, rec.mag]))
    _write(tmp_path / "messy.csv", rows)
    clean, messy = read_csv(str(tmp_path / "clean.csv")), read_csv(str(tmp_path / "messy.csv"))
    assert messy.time_report == TimeReport(fused, identical, back, 2, pytest.approx(0.11), pytest.approx(0.05))
    x_clean = run_log(model, clean)[0]
    x_messy = run_log(model, messy)[0]
    at = np.searchsorted(clean.t, messy.t)
    assert np.allclose(clean.t[at], messy.t, rtol=0, atol=1e-9)
    err = metrics.error_angles(x_messy[:, :4], x_clean[at, :4])[0]
    rms = float(np.sqrt(np.mean(err ** 2)))
    print(f"messy against clean: RMS {rms:.4f}°, worst {err.max():.4f}°")
    assert rms <= 0.05
    res = run_cli("run", "--input", "messy.csv", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert (f"time stamps: {fused} repeated stamps fused, {identical} identical rows dropped, {back} going back, "
            "2 gaps over 50 ms, the longest interval 0.11 s") in res.stdout
    strict = run_cli("run", "--input", "messy.csv", "--strict-time", "--output", "s.csv", cwd=tmp_path)
    assert strict.returncode == 2 and "duplicated time at row" in strict.stderr and not (tmp_path / "s.csv").exists()


def write_mat(path, hdf5, version):
    """BROAD's HDF5 trial ``hdf5`` as the dataset's MAT file: the same arrays under the
    same names, ``movement`` N×1 uint8 and ``sampling_rate`` 1×1; version 5 by scipy.io,
    7.3 as MATLAB writes it (HDF5 behind a 512-byte text header, each array transposed)."""
    import h5py
    import scipy.io

    with h5py.File(hdf5, "r") as f:
        arrays = {k: np.asarray(f[k]) for k in f}
        rate = float(f.attrs["sampling_rate"])
    arrays["movement"] = arrays["movement"].astype(np.uint8).reshape(-1, 1)
    arrays["sampling_rate"] = np.array([[rate]])
    if version == 5:
        scipy.io.savemat(path, arrays)
        return path
    with h5py.File(path, "w", userblock_size=512) as f:
        for k, v in arrays.items():
            f[k] = v.T
    with open(path, "r+b") as fh:
        fh.write(b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: Tue Dec 22 2026 HDF5 schema 1.00 .".ljust(116))
    return path


@needs_data
def test_broad_mat_files_read_as_their_hdf5(tmp_path):
    """The 8 dev trials as MAT files (version 5 and 7.3): every array the same as the
    HDF5's, bit for bit, so every estimate and figure is the same; `run` on a MAT file
    gives the HDF5's estimates (≤ 1e-12: equal); `bench --data` on a folder of MAT files
    says what it read and scores the trial as the HDF5's."""
    trials = broad_trials(BROAD)
    assert len(trials) == 8
    for path in trials:
        ref = read_broad(path)
        for version in (5, 7.3):
            got = read_broad(write_mat(str(tmp_path / f"{ref.name}.mat"), path, version))
            for field in ("t", "gyr", "acc", "mag", "q_ref", "movement", "pos"):
                assert np.array_equal(getattr(got, field), getattr(ref, field), equal_nan=True), (path, field)
            assert got.name == ref.name and got.frame == ref.frame
    (tmp_path / "mat").mkdir()
    one = trials[0]
    mat = write_mat(str(tmp_path / "mat" / os.path.basename(one).replace(".hdf5", ".mat")), one, 5)
    head = read_broad(one)
    res = run_cli("run", "--input", mat, "--output", "m.csv", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    res = run_cli("run", "--input", one, "--output", "h.csv", cwd=tmp_path)
    est_mat, est_h5 = (np.loadtxt(tmp_path / n, delimiter=",", skiprows=1) for n in ("m.csv", "h.csv"))
    assert np.abs(est_mat - est_h5).max() <= 1e-12
    bench_mat = run_cli("bench", "--data", "mat", "--estimators", "epahrs", cwd=tmp_path)
    assert bench_mat.returncode == 0, bench_mat.stderr
    assert "mat: 1 trials, 1 MAT" in bench_mat.stdout
    figure = bench.bench([head], ["epahrs"])["trials"][head.name]["epahrs"]["total_rmse_deg"]
    assert f"{figure:.2f}" in bench_mat.stdout.split(head.name, 1)[1].splitlines()[0]


def _line_within(stream, seconds):
    """The next line of ``stream``, or ``None`` if none comes within ``seconds``."""
    ready, _, _ = select.select([stream], [], [], seconds)
    return stream.readline() if ready else None


def test_a_live_stream_gives_each_estimate_before_the_next_sample(tmp_path):
    """`run --input - --output -` through a pipe: the estimate of each of the first 30
    samples is read before the next is written; the rest written at once with a bad line
    among them, which is one line on standard error and skipped; the estimates are those
    of `run` on the same rows as a file (equal: the same C, the same rule)."""
    rec = _motion(seconds=5.0)
    rows = np.column_stack([rec.t, rec.gyr, rec.acc, rec.mag])
    _write(tmp_path / "log.csv", rows)
    lines = (tmp_path / "log.csv").read_text().splitlines(keepends=True)
    proc = subprocess.Popen([sys.executable, "-m", "epahrs.cli", "run", "--input", "-", "--output", "-"],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=tmp_path)
    try:
        proc.stdin.write(lines[0])
        proc.stdin.flush()
        out = [_line_within(proc.stdout, 60)]
        for k, line in enumerate(lines[1:31]):
            proc.stdin.write(line)
            proc.stdin.flush()
            got = _line_within(proc.stdout, 60)
            assert got is not None and float(got.split(",")[0]) == pytest.approx(rec.t[k], abs=1e-9), (k, got)
            out.append(got)
        proc.stdin.writelines(lines[31:100] + ["0.99,not,a,number,0,0,0,0,0,0\n"] + lines[100:])
        proc.stdin.close()
        out += proc.stdout.readlines()
        err = proc.stderr.read()
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0 and "stdin: line 101: a field that is not a number; skipped" in err, err
    live = np.loadtxt(out, delimiter=",", skiprows=1)
    res = run_cli("run", "--input", "log.csv", "--output", "file.csv", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert np.array_equal(live, np.loadtxt(tmp_path / "file.csv", delimiter=",", skiprows=1))


def test_csv_dialects_a_semicolon_decimal_commas_and_a_units_row(tmp_path):
    """A log written by a European spreadsheet (``;`` between fields, ``,`` as the decimal
    point) with a row of units under the header (ms, deg/s, g, µT; a reference column
    with ``-``): the same log as the project's CSV of the same values in s, rad/s and
    m/s² (to rounding of the unit factors)."""
    rec = _motion(seconds=3.0)
    _write(tmp_path / "plain.csv", np.column_stack([rec.t, rec.gyr, rec.acc, rec.mag]))
    units = ["ms"] + ["deg/s"] * 3 + ["g"] * 3 + ["uT"] * 3 + ["-"]
    body = np.column_stack([1e3 * rec.t, np.degrees(rec.gyr), rec.acc / 9.80665, rec.mag, np.ones(len(rec.t))])
    lines = [";".join(HEADER.split(",") + ["movement"]), ";".join(units)]
    lines += [";".join(f"{v:.12g}".replace(".", ",") for v in row) for row in body]
    (tmp_path / "sheet.csv").write_text("\n".join(lines) + "\n")
    plain, sheet = read_csv(str(tmp_path / "plain.csv")), read_csv(str(tmp_path / "sheet.csv"))
    for field in ("t", "gyr", "acc", "mag"):
        assert np.allclose(getattr(sheet, field), getattr(plain, field), rtol=1e-9, atol=1e-12), field
    assert sheet.movement.all()
    res = run_cli("run", "--input", "sheet.csv", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert np.loadtxt(tmp_path / "sheet.est.csv", delimiter=",", skiprows=1).shape == (len(rec.t), 21)


def _streams_of_a_motion(seconds=30.0, fine=4000.0, seed=3):
    """A turning motion on a fine clock (``fine`` Hz) and readers of it: ``gyro(stamps)``
    the mean rate over each interval between stamps (fine-clock indices), ``reading(stamps,
    v, sigma)`` the body-frame view of ``v`` (N) at each stamp, with noise; the truth at
    a stamp. Stamps at ``rate`` with ``jitter`` (relative) from ``stamps``."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds * fine) + 1) / fine
    mid = t[:-1] + 0.5 / fine
    omega = np.clip((mid - 2) / 2, 0, 1)[:, None] * np.column_stack(
        [0.6 * np.sin(0.9 * mid), 0.4 * np.cos(0.7 * mid), 0.8 * np.sin(0.3 * mid)])
    q = [quat.from_euler(0.2, -0.1, 0.5)]
    for w in omega:
        q.append(simulator.step(q[-1], w, 1 / fine))
    q = np.array(q)
    rot = Rotation.from_quat(q[:, [1, 2, 3, 0]])  # body → N

    def stamps(rate, jitter):
        dt = (1 / rate) * (1 + rng.uniform(-jitter, jitter, int(seconds * rate)))
        return np.round(np.cumsum(dt)[np.cumsum(dt) < seconds - 0.05] * fine).astype(int)

    def gyro(idx):
        prev = np.r_[0, idx[:-1]]
        return (rot[prev].inv() * rot[idx]).as_rotvec() / ((idx - prev) / fine)[:, None] + \
            0.003 * rng.standard_normal((len(idx), 3))

    def reading(idx, v, sigma):
        return rot[idx].inv().apply(v) + sigma * rng.standard_normal((len(idx), 3))

    return stamps, gyro, reading, (lambda idx: q[idx]), fine


def test_three_streams_on_their_own_clocks_run_as_one_clock(tmp_path):
    """A gyro at 400 Hz, an accelerometer at 100 Hz and a magnetometer at 25 Hz, each
    with ±5 % jitter on its own stamps, as a folder of one file per sensor and as one
    CSV of one sensor a row: both read to the same log on the gyro's clock, and its
    attitude error (RMS after 10 s) is within 1.1× of the same motion sampled on one
    400 Hz clock (measured 0.60° against 1.26°: the slower accelerometer is trusted
    less, and this gyro is unbiased); `run` takes the folder and the CSV with no flag
    (it starts on the first sample with both readings, 0.4 s in)."""
    stamps, gyro, reading, truth, fine = _streams_of_a_motion()
    g, h = np.array([0.0, 0.0, 9.81]), 50 * np.array([0.0, math.cos(1.0), -math.sin(1.0)])
    one = stamps(400, 0.0)
    clock = Log("one", one / fine, gyro(one), reading(one, g, 0.05), reading(one, h, 0.25), frame="ENU")
    ig, ia, im = stamps(400, 0.05), stamps(100, 0.05), stamps(25, 0.05)
    streams = {"Gyroscope": (ig, gyro(ig)), "Accelerometer": (ia, reading(ia, g, 0.05)),
               "Magnetometer": (im, reading(im, h, 0.25))}
    (tmp_path / "phone").mkdir()
    rows = []
    for sensor, (idx, v) in streams.items():
        np.savetxt(tmp_path / "phone" / f"{sensor}.csv", np.column_stack([idx / fine, v]), delimiter=",",
                   header="time,x,y,z", comments="", fmt="%.10g")
        rows += [f"{k / fine:.10g},{sensor},{x:.10g},{y:.10g},{z:.10g}" for k, (x, y, z) in zip(idx, v)]
    rows.sort(key=lambda line: float(line.split(",")[0]))
    (tmp_path / "long.csv").write_text("\n".join(["t,sensor,x,y,z"] + rows) + "\n")
    folder, long = read_log(str(tmp_path / "phone")), read_log(str(tmp_path / "long.csv"))
    for field in ("t", "gyr", "acc", "mag"):
        assert np.array_equal(getattr(folder, field), getattr(long, field), equal_nan=True), field
    assert np.isfinite(folder.acc[:, 0]).mean() == pytest.approx(0.25, abs=0.01)
    assert np.isfinite(folder.mag[:, 0]).mean() == pytest.approx(1 / 16, abs=0.005)

    def rms(log):
        x = run_log(model, log)[0]
        err = metrics.error_angles(x[:, :4], truth(np.round(log.t * fine).astype(int)))[0]
        return float(np.sqrt(np.mean(err[log.t > 10] ** 2)))

    merged, single = rms(folder), rms(check_log(clock))
    print(f"three streams {merged:.3f}°, one clock {single:.3f}°")
    assert merged <= 1.1 * single
    for path in ("phone", "long.csv"):
        res = run_cli("run", "--input", path, "--output", f"{path}.est.csv", cwd=tmp_path)
        assert res.returncode == 0 and "9D, magnetometer at 6.2" in res.stdout, res.stdout + res.stderr


def test_write_chooses_the_columns_of_run_and_of_the_live_stream(tmp_path):
    """`--write q,gravity`: `t`, the quaternion and the gravity columns, the values of
    the full run's same columns; the live stream writes the same; an unknown group is
    refused before the run, naming the known ones."""
    rec = _motion(seconds=2.0)
    _write(tmp_path / "log.csv", np.column_stack([rec.t, rec.gyr, rec.acc, rec.mag]))
    for args in ((), ("--write", "q,gravity")):
        res = run_cli("run", "--input", "log.csv", "--output", f"o{len(args)}.csv", *args, cwd=tmp_path)
        assert res.returncode == 0, res.stderr
    full = np.genfromtxt(tmp_path / "o0.csv", delimiter=",", names=True)
    some = np.genfromtxt(tmp_path / "o2.csv", delimiter=",", names=True)
    assert some.dtype.names == ("t", "qw", "qx", "qy", "qz", "grav_x", "grav_y", "grav_z")
    for name in some.dtype.names:
        assert np.array_equal(some[name], full[name]), name
    live = subprocess.run([sys.executable, "-m", "epahrs.cli", "run", "--input", "-", "--write", "q,gravity"],
                          input=(tmp_path / "log.csv").read_text(), capture_output=True, text=True, cwd=tmp_path)
    assert live.returncode == 0 and live.stdout == (tmp_path / "o2.csv").read_text(), live.stderr
    bad = run_cli("run", "--input", "log.csv", "--output", "bad.csv", "--write", "q,foo", cwd=tmp_path)
    assert bad.returncode == 2 and "unknown column group(s) foo" in bad.stderr and "gravity" in bad.stderr
    assert not (tmp_path / "bad.csv").exists()
