"""The command line on bad input: one line on stderr, exit code 2, no traceback, and no
output file (partial or temporary) left behind. Driven as a user drives it."""

import os
import subprocess
import sys

import numpy as np
import pytest


def run_cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "epahrs.cli", *args], cwd=cwd, capture_output=True, text=True)


def good_csv(path, n=50):
    t = np.arange(n) * 0.01
    cols = np.column_stack([t, np.zeros((n, 3)), np.tile([0, 0, 9.81], (n, 1)), np.tile([20.0, 0, 40.0], (n, 1))])
    header = "t,gyr_x,gyr_y,gyr_z,acc_x,acc_y,acc_z,mag_x,mag_y,mag_z"
    np.savetxt(path, cols, delimiter=",", header=header, comments="", fmt="%.6g")
    return path


def assert_one_line_error(res, *words):
    assert res.returncode == 2, (res.returncode, res.stdout, res.stderr)
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in res.stderr, res.stderr
    for word in words:
        assert word in lines[0], lines[0]


def leftovers(folder):
    return sorted(f for f in os.listdir(folder) if f.startswith(".epahrs_") or f.endswith(".tmp"))


@pytest.mark.parametrize("case,words", [
    ("missing", ["no such file"]),
    ("garbage_hdf5", ["bad.hdf5"]),
    ("unknown_extension", ["format"]),
    ("missing_column", ["missing column"]),
    ("not_a_number", ["bad.csv"]),
    ("empty", ["bad.csv"]),
])
def test_run_refuses_bad_inputs(tmp_path, case, words):
    inputs = {
        "missing": ("nothere.csv", None),
        "garbage_hdf5": ("bad.hdf5", b"\x89HDF\r\n garbage" * 10),
        "unknown_extension": ("log.txt", b"t,gyr_x\n0,0\n"),
        "missing_column": ("bad.csv", b"t,gyr_x,gyr_y\n0,0,0\n"),
        "not_a_number": ("bad.csv", None),
        "empty": ("bad.csv", b""),
    }
    name, content = inputs[case]
    path = tmp_path / name
    if content is not None:
        path.write_bytes(content)
    elif case == "not_a_number":
        good_csv(path)
        text = path.read_text().splitlines()
        text[3] = text[3].replace("0", "zero", 1)
        path.write_text("\n".join(text) + "\n")
    res = run_cli("run", "--input", str(path), "--output", "est.csv", cwd=tmp_path)
    assert_one_line_error(res, *words)
    assert not (tmp_path / "est.csv").exists() and not leftovers(tmp_path)


@pytest.mark.parametrize("where", ["missing_folder", "under_a_file", "a_folder"])
def test_unwritable_outputs_fail_before_the_work(tmp_path, where):
    good_csv(tmp_path / "log.csv")
    (tmp_path / "afile").write_text("x")
    (tmp_path / "adir").mkdir()
    target = {"missing_folder": "nope/est.csv", "under_a_file": "afile/est.csv", "a_folder": "adir"}[where]
    res = run_cli("run", "--input", "log.csv", "--output", target, cwd=tmp_path)
    assert_one_line_error(res, target)
    assert "samples" not in res.stdout  # refused before running
    json_target = "afile/sub/t.json" if where == "under_a_file" else ("adir" if where == "a_folder" else None)
    if json_target:
        res = run_cli("torque", "--json", json_target, cwd=tmp_path)
        assert_one_line_error(res, json_target)
    assert sorted(os.listdir(tmp_path)) == ["adir", "afile", "log.csv"]
    assert os.listdir(tmp_path / "adir") == []


def test_run_writes_estimates_for_a_good_log(tmp_path):
    """A still sensor read in NED and in ENU: each run at the attitude the sample
    implies (NED: body z up, so rolled by π; ENU: level, body x north, so yawed by
    90°), and the two related by the fixed NED → ENU rotation."""
    good_csv(tmp_path / "log.csv")
    est = {}
    for frame in ("NED", "ENU"):
        res = run_cli("run", "--input", "log.csv", "--output", f"{frame}.csv", "--frame", frame, cwd=tmp_path)
        assert res.returncode == 0, res.stderr
        est[frame] = np.loadtxt(tmp_path / f"{frame}.csv", delimiter=",", skiprows=1)
        assert est[frame].shape == (50, 21)
    from epahrs.symbolic import quaternion as quat

    s = np.sqrt(0.5)
    for frame, q in (("NED", [0.0, 1.0, 0.0, 0.0]), ("ENU", [s, 0.0, 0.0, s])):
        worst = max(quat.angle(quat.error(qk, q)) for qk in est[frame][:, 1:5])
        assert worst <= 1e-9, (frame, worst)  # measured 0 to rounding: no motion, no noise
    m = quat.from_rotvec(np.pi * np.array([1.0, 1.0, 0.0]) / np.sqrt(2))  # r_ENU = M r_NED
    mapped = [quat.product(m, qk) for qk in est["NED"][:, 1:5]]
    assert max(quat.angle(quat.error(a, b)) for a, b in zip(mapped, est["ENU"][:, 1:5])) <= 1e-12
    assert not leftovers(tmp_path)


def test_bench_and_generate_refusals(tmp_path):
    (tmp_path / "empty").mkdir()
    assert_one_line_error(run_cli("bench", "--data", "empty", cwd=tmp_path), "no .hdf5")
    assert_one_line_error(run_cli("bench", "--data", "nowhere", cwd=tmp_path), "no such folder")
    (tmp_path / "trials").mkdir()
    (tmp_path / "trials" / "01_x.hdf5").write_bytes(b"not hdf5")
    assert_one_line_error(run_cli("bench", "--data", "trials", "--estimators", "epahrs", cwd=tmp_path), "01_x.hdf5")
    assert_one_line_error(run_cli("bench", "--data", "trials", "--estimators", "kalman", cwd=tmp_path), "kalman")
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("keep me")
    assert_one_line_error(run_cli("generate", "--out", "mine", cwd=tmp_path), "refusing")
    assert (tmp_path / "mine" / "notes.txt").read_text() == "keep me"
    (tmp_path / "afile").write_text("x")
    assert_one_line_error(run_cli("generate", "--out", "afile", cwd=tmp_path), "afile")
    assert not leftovers(tmp_path)
