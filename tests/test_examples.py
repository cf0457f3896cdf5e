"""The example models a user starts from, each a file plus one command line: its C
against its IPOPT reference and against the Python run of the same solver."""

import json
import os
import subprocess
import sys

import pytest

from epahrs.codegen.build import c_compiler_available

EXAMPLES = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "examples")
MODELS = ("huber_accelerometer.py", "bias_state.py", "cauchy_magnetometer.py", "default_with_mag_offset.py")


@pytest.mark.skipif(not c_compiler_available(), reason="needs a C compiler")
@pytest.mark.parametrize("example", MODELS)
@pytest.mark.parametrize("real", ["double", "float"])
def test_example_compare(tmp_path, example, real):
    out = tmp_path / "cmp.json"
    res = subprocess.run([sys.executable, "-m", "epahrs.cli", "compare", "--model",
                          f"{os.path.join(EXAMPLES, example)}:model", "--real", real, "--samples", "400",
                          "--json", str(out)], capture_output=True, text=True)
    assert res.returncode == 0, res.stdout + res.stderr
    fig = json.loads(out.read_text())
    assert fig["samples"] == 400
    assert fig["max_angle_diff_deg"] <= {"double": 0.01, "float": 0.05}[real]
    if real == "double":
        assert fig["max_quat_diff_vs_python"] <= 1e-10
        assert fig["max_state_diff_vs_python"] <= 1e-10
    else:  # single precision against the double Python run
        assert fig["max_quat_diff_vs_python"] <= 1e-4
