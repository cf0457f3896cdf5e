"""The three example scripts a user starts from, run as a user runs them."""

import os
import re
import subprocess
import sys

EXAMPLES = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "examples")


def run(script, cwd):
    return subprocess.run([sys.executable, os.path.join(EXAMPLES, script)], cwd=cwd, capture_output=True, text=True)


def test_prototype_generate_compare(tmp_path):
    proto = run("prototype_variant.py", tmp_path)
    assert proto.returncode == 0, proto.stderr
    errs = dict(re.findall(r"^(\w+)\s+mean attitude error.*?: ([\d.]+)°", proto.stdout, re.M))
    assert float(errs["huber"]) < 0.5 * float(errs["quadratic"])  # the robust loss pays

    gen = run("generate_variant.py", tmp_path)
    assert gen.returncode == 0, gen.stderr
    assert (tmp_path / "variant_c" / "robust_newton.c").exists()

    cmp_ = run("compare_variant.py", tmp_path)
    assert cmp_.returncode == 0, cmp_.stdout + cmp_.stderr
    diff = float(re.search(r"max \|x_C - x_ipopt\| = ([\d.e+-]+)", cmp_.stdout).group(1))
    assert diff <= 1e-8
