"""The `epahrs` command line, run as a user runs it."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from epahrs.cli import build_parser
from epahrs.data import simulator
from epahrs.symbolic import quaternion as quat


def run_cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "epahrs.cli", *args], cwd=cwd, capture_output=True, text=True)


def test_demo_writes_table_json_and_plots(tmp_path):
    """`epahrs demo` (plots into out/, progress bars) and --json, every scenario cut to its
    first 20 s (``--seconds``: paper-sim's convergence from 90° and 180°, paper-exp's
    motion; `make demo` runs them whole, the README's figures)."""
    res = run_cli("demo", "--json", "figures/demo.json", "--seconds", "20", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    data = json.loads((tmp_path / "figures" / "demo.json").read_text())
    for name in ("paper-sim", "paper-exp"):
        entry = data["scenarios"][name]
        assert entry["max_embedded_ipopt_angle_deg_by_preset"]["epahrs"] <= 0.01
        assert max(entry["max_embedded_ipopt_diff_per_sample_by_preset"].values()) <= 5e-4
        assert set(entry["methods"]) == {"epahrs/ipopt", "epahrs/embedded", "epahrs-paper/ipopt",
                                         "epahrs-paper/embedded", "mekf", "aekf", "epahrs/C double",
                                         "epahrs/C float"}
        assert entry["max_c_ipopt_angle_deg"]["double"] <= 0.01 and entry["max_c_ipopt_angle_deg"]["float"] <= 0.05
        for m in entry["methods"].values():
            assert set(m) == {"rmse_total_deg", "rmse_inclination_deg", "rmse_heading_deg", "convergence_time_s"}
        # the printed table carries the same figure as the JSON
        assert f"{entry['methods']['epahrs/ipopt']['rmse_total_deg']:.2f}" in res.stdout
        png = (tmp_path / entry["plot"]).read_bytes()
        assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20000
    assert data["extreme_initial_errors"]["180"]["epahrs/embedded"]["convergence_time_s"] is not None
    assert data["seconds"] == 20 and data["scenarios"]["paper-sim"]["samples"] == 2001


def test_compare_json_and_exit_code(tmp_path):
    res = run_cli("compare", "--scenario", "paper-exp", "--real", "float", "--json", "c.json", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    data = json.loads((tmp_path / "c.json").read_text())
    assert data["real"] == "float" and data["scenario"] == "paper-exp" and data["samples"] == 4000
    assert data["model"] == "epahrs" and data["ok"] and data["max_angle_diff_deg"] <= 0.05
    assert data["max_quat_diff_vs_python"] <= 2e-4  # float C against the double Python run
    assert f"{data['max_angle_diff_deg']:.3e}" in res.stdout


def test_torque_json_plot_and_refusal(tmp_path):
    res = run_cli("torque", "--json", "t.json", "--plot", "figs", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    data = json.loads((tmp_path / "t.json").read_text())
    assert data["max_diff_symbolic_vs_control"] <= 1e-10
    assert data["max_diff_generated_vs_symbolic"] <= 1e-12 and data["max_rel_diff_generated_float"] <= 1e-4
    assert data["steady_state_error"] <= 1e-9 and data["lag_s"] > 0
    assert (tmp_path / "figs" / "torque.png").read_bytes()[:4] == b"\x89PNG"
    bad = run_cli("torque", "--p", "1.2", cwd=tmp_path)
    assert bad.returncode == 2 and "p must be in [0, 1)" in bad.stderr and "Traceback" not in bad.stderr


def test_unknown_command_is_a_usage_error(tmp_path):
    res = run_cli("frobnicate", cwd=tmp_path)
    assert res.returncode == 2 and "invalid choice" in res.stderr


def synthetic_trial(path, seconds=20.0, rate=100.0):
    """A small trial in BROAD's HDF5 layout: a slow turn, noise-free, its truth as the
    reference; the whole of it marked as movement."""
    import h5py

    t = np.arange(int(seconds * rate)) / rate
    omega = np.column_stack([0.2 * np.sin(0.5 * t), 0.1 * np.cos(0.3 * t), 0.3 * np.ones_like(t)])
    q = [quat.from_euler(0.1, -0.2, 0.3)]
    for k in range(1, len(t)):
        q.append(simulator.step(q[-1], omega[k - 1], 1 / rate))  # q ⊗ exp(½ ω Δt)
    q = np.array(q)
    g, h = np.array([0.0, 0.0, -9.81]), np.array([0.0, math.cos(1.0), -math.sin(1.0)])  # ENU, dip 57°
    to_body = simulator.dcms(q)
    with h5py.File(path, "w") as f:
        f["imu_gyr"] = omega
        f["imu_acc"] = to_body @ -g
        f["imu_mag"] = 50 * to_body @ h
        f["opt_quat"] = q
        f["movement"] = np.ones(len(t), dtype=int)
        f.attrs["sampling_rate"] = rate
    return path


def _after(text, marker):
    """The number printed right after ``marker`` in ``text``."""
    return float(text.split(marker, 1)[1].split()[0].rstrip("°,"))


def _check_run(out):
    # Noise-free synthetic trial: measured 0.104° (default preset, C double), 0.121°
    # smoothed (its readings are instants, which the default preset takes for means over
    # the interval: 0.088° and 0.096° with reading_lag 0, before the smoother's
    # velocity). A frame or sign error costs degrees; 0.15° is the measured values plus
    # 45 % and 24 %.
    assert "total " in out and _after(out, "total ") <= 0.15


def _check_bench(out):
    # The epahrs cell of the mean: the same trial as `run`'s, so the same bound.
    line = next(l for l in out.splitlines() if l.startswith("mean all"))
    assert float(line.split()[2].split("/")[0]) <= 0.15


def _check_tune(out):
    """The row printed as best is the lowest mean of every grid row printed before it."""
    lines = out.splitlines()
    k = lines.index("best (lowest mean over the rates):")
    grid = [l for l in lines[:k] if "mean " in l and l.startswith("  ")]
    assert len(grid) == 27  # 3 × 3 × 3
    means = [_after(l, "mean ") for l in grid]
    best = lines[k + 1]
    assert _after(best, "mean ") == min(means)
    assert best.split("K=1")[0].split() == grid[means.index(min(means))].split("K=1")[0].split()


def _check_torque(out):
    # measured 3.3e-12 N m; test_torque.py holds the same bound on the same figure
    assert _after(out, "max |symbolic - python-control|: ") <= 1e-10


def _check_perf(out):
    # the C against IPOPT: measured 1.3e-3° and 2.2e-3° (whole scenarios; the largest in
    # paper-sim's convergence from 90°, within its first 2,000 updates), the product's 0.01°
    lines = out.splitlines()
    k = next(i for i, l in enumerate(lines) if l.startswith("worst attitude difference"))
    worst = [float(lines[i].split()[1]) for i in (k + 1, k + 2)]
    assert max(worst) <= 5e-3


def _check_compare(out):
    assert _after(out, "C vs IPOPT ") <= 5e-3  # measured 1.3e-3°, as perf's


#: Each command with only its required arguments (and, for the four long ones, a small
#: size: the first 2,000 updates of each scenario against IPOPT, 2,000 fuzz executions,
#: 100,000 updates of the long run; their full sizes are the benchmarks', and their
#: figures are tested in test_robustness.py and test_perf.py), what its output must show,
#: and what must hold of the figures it prints. (``demo`` runs in
#: test_demo_writes_table_json_and_plots.)
CHECKS = {"run": _check_run, "smooth": _check_run, "bench": _check_bench, "tune": _check_tune, "torque": _check_torque,
          "perf": _check_perf, "compare": _check_compare}
REQUIRED_ONLY = {
    "generate": ([], "wrote"),
    "compare": (["--samples", "2000"], "worst attitude difference, C vs IPOPT"),
    "torque": ([], "max |symbolic - python-control|"),
    "run": (["--input", "trial.hdf5"], "against the reference"),
    "smooth": (["--input", "trial.hdf5"], "smoothed (the whole log)"),
    "bench": (["--data", "trials"], "mean all"),
    "tune": (["--data", "trials"], "best (lowest mean over the rates)"),
    "fuzz": (["--execs", "2000"], "no violation"),
    "longrun": (["--updates", "100000"], "rejected 0"),
    "perf": (["--samples", "2000"], "worst attitude difference, generated C (double) vs IPOPT run (first 2000"),
}


def test_every_command_is_covered():
    commands = set(build_parser()._subparsers._group_actions[0].choices)
    assert commands == set(REQUIRED_ONLY) | {"demo"}


#: ``perf`` on the worker of tests/test_perf.py: the counts of the same library are
#: measured once (``perf.counted``).
@pytest.mark.parametrize("command", [pytest.param(c, marks=pytest.mark.xdist_group("perf")) if c == "perf" else c
                                     for c in sorted(REQUIRED_ONLY)])
def test_command_runs_with_only_its_required_arguments(command, tmp_path):
    (tmp_path / "trials").mkdir()
    synthetic_trial(tmp_path / "trials" / "01_undisturbed_synthetic.hdf5")
    synthetic_trial(tmp_path / "trial.hdf5")
    args, expected = REQUIRED_ONLY[command]
    res = run_cli(command, *args, cwd=tmp_path)
    assert res.returncode == 0, res.stderr[-2000:]
    assert expected in res.stdout, res.stdout[-2000:]
    if command in CHECKS:
        CHECKS[command](res.stdout)
    if command == "run":  # the built-in model's blocks, its bias and offset signals and its outputs, by their columns
        assert (tmp_path / "trial.est.csv").read_text().split("\n", 1)[0] == \
            "t,qw,qx,qy,qz,ax,ay,az,bx,by,bz,off_x,off_y,off_z,cal_state,lin_x,lin_y,lin_z,grav_x,grav_y,grav_z"
        est = np.loadtxt(tmp_path / "trial.est.csv", delimiter=",", skiprows=1)
        assert est.shape == (2000, 21)
    if command == "generate":
        assert (tmp_path / "generated_c" / "include" / "epahrs.h").is_file()


def test_perf_batch_prints_the_cost_of_a_long_log(tmp_path):
    """`epahrs perf --batch N` (here a short log): the figures it prints are those of its JSON."""
    res = run_cli("perf", "--batch", "20000", "--quiet", "--json", "b.json", cwd=tmp_path)
    assert res.returncode == 0, res.stderr[-2000:]
    data = json.loads((tmp_path / "b.json").read_text())
    assert 19_000 < data["samples"] < 20_000 and data["run_seconds"] > 0 and data["run_peak_mb"] > 0
    assert data["smooth_seconds"] > 0 and data["smooth_peak_mb"] > 0
    assert f"{data['run_log_samples_per_s']:,.0f} samples/s" in res.stdout
    assert f"{data['smooth_seconds']:.2f} s wall, peak memory {data['smooth_peak_mb']:.0f} MB" in res.stdout
    assert 19_000 < data["live_rows"] < 20_000 and data["live_rows_per_s"] > 0
    assert f"{data['live_rows_per_s']:,.0f} rows/s" in res.stdout
    assert f"median {data['live_latency_ms_median']:.2f} ms" in res.stdout


def test_run_and_bench_take_a_model(tmp_path):
    """`run --model` and `bench --model` on a synthetic trial: the model's estimates,
    scored like the built-in's, and its column beside the estimators'."""
    import os

    example = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "examples", "bias_state.py")
    (tmp_path / "trials").mkdir()
    synthetic_trial(tmp_path / "trials" / "01_undisturbed_synthetic.hdf5")
    synthetic_trial(tmp_path / "trial.hdf5")
    res = run_cli("run", "--model", f"{example}:model", "--input", "trial.hdf5", "--output", "m.csv", cwd=tmp_path)
    assert res.returncode == 0, res.stderr[-2000:]
    head = (tmp_path / "m.csv").read_text().splitlines()[0]
    assert head == "t,qw,qx,qy,qz,a_0,a_1,a_2,b_0,b_1,b_2"
    est = np.loadtxt(tmp_path / "m.csv", delimiter=",", skiprows=1)
    assert est.shape == (2000, 11)
    total = float(res.stdout.split("total ")[1].split("°")[0])
    assert total <= 0.10  # noise-free: measured 0.076°; a model off its truth by a frame error is degrees away
    res = run_cli("bench", "--data", "trials", "--estimators", "epahrs", "--model", f"{example}:model",
                  "--json", "b.json", cwd=tmp_path)
    assert res.returncode == 0, res.stderr[-2000:]
    data = json.loads((tmp_path / "b.json").read_text())
    row = data["trials"]["01_undisturbed_synthetic"]
    assert set(row) == {"epahrs", "bias_state"}
    assert row["bias_state"]["total_rmse_deg"] == pytest.approx(total, abs=5e-4)  # run prints 3 decimals
    bad = run_cli("compare", "--model", "nothing.py:model", cwd=tmp_path)
    assert bad.returncode == 2 and "no file 'nothing.py'" in bad.stderr and "Traceback" not in bad.stderr


def test_param_sets_the_built_in_model_on_run_and_bench(tmp_path):
    """`--param` without `--model`: the preset's fields changed, as `preset(...)` changes
    them in Python; a name not in the table, or a flag given a number, refused by name."""
    from epahrs import preset
    from epahrs.evaluation.bench import run_ours
    from epahrs.data.readers import read_broad

    synthetic_trial(tmp_path / "trial.hdf5")
    res = run_cli("run", "--input", "trial.hdf5", "--output", "p.csv", "--param", "tau_acc=3,rest_bias=false",
                  cwd=tmp_path)
    assert res.returncode == 0, res.stderr[-2000:]
    est = np.loadtxt(tmp_path / "p.csv", delimiter=",", skiprows=1)
    log = read_broad(str(tmp_path / "trial.hdf5"))
    changed = run_ours(log, preset("default", frame=log.frame, tau_acc=3.0, rest_bias=False))[0]
    default = run_ours(log, preset("default", frame=log.frame))[0]
    assert np.abs(est[:, 1:8] - changed).max() <= 1e-9  # the CSV's 10 digits
    assert np.abs(est[:, 1:8] - default).max() > 1e-4  # and the change did something
    (tmp_path / "trials").mkdir()
    synthetic_trial(tmp_path / "trials" / "01_undisturbed_synthetic.hdf5")
    res = run_cli("bench", "--data", "trials", "--estimators", "epahrs", "--param", "tau_acc=3,rest_bias=false",
                  "--json", "b.json", "--quiet", cwd=tmp_path)
    assert res.returncode == 0, res.stderr[-2000:]
    fig = json.loads((tmp_path / "b.json").read_text())["trials"]["01_undisturbed_synthetic"]["epahrs"]
    from epahrs.evaluation.bench import score

    assert fig["total_rmse_deg"] == pytest.approx(score(log, changed[:, :4])["total_rmse_deg"], abs=1e-12)
    for param, words in (("nope=1", "model 'epahrs' has no parameter 'nope'"),
                         ("rest_bias=2", "rest_bias is a flag: give true or false")):
        bad = run_cli("run", "--input", "trial.hdf5", "--output", "q.csv", "--param", param, cwd=tmp_path)
        assert bad.returncode == 2 and words in bad.stderr and "Traceback" not in bad.stderr, bad.stderr


def test_fuzz_takes_a_model(tmp_path):
    """``epahrs fuzz --model``: the model's library with the one fuzz harness, under
    ASan/UBSan; the line it prints counts accepted and rejected calls."""
    import os
    import re

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    res = run_cli("fuzz", "--model", os.path.join(root, "examples", "bias_state.py") + ":model", "--execs", "300",
                  cwd=tmp_path)
    assert res.returncode == 0, res.stderr[-2000:]
    accepted, rejected = (int(re.search(rf"([\d,]+) {w}", res.stdout).group(1).replace(",", ""))
                          for w in ("calls accepted", "rejected"))
    assert accepted > 300 and rejected > 300, res.stdout
    assert "no violation" in res.stdout
