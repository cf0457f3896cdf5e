"""The `epahrs` command line, run as a user runs it."""

import json
import subprocess
import sys


def run_cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "epahrs.cli", *args], cwd=cwd, capture_output=True, text=True)


def test_demo_writes_table_json_and_plots(tmp_path):
    res = run_cli("demo", "--quiet", "--out", "plots", "--json", "figures/demo.json", cwd=tmp_path)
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


def test_compare_json_and_exit_code(tmp_path):
    res = run_cli("compare", "--scenario", "paper-exp", "--real", "float", "--json", "c.json", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    data = json.loads((tmp_path / "c.json").read_text())
    assert data["real"] == "float" and data["scenario"] == "paper-exp" and data["samples"] == 4001
    assert data["max_quat_diff"] <= 2e-4 and data["max_angle_diff_deg"] <= 0.05
    assert f"{data['max_quat_diff']:.3e}" in res.stdout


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
