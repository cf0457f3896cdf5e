"""The package as a user installs it: a wheel built from the checkout, installed into a
fresh virtual environment, run from a folder outside the checkout."""

import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
#: One worker runs these (``make test`` runs the suite in parallel): the module's fixture
#: is built once.
pytestmark = pytest.mark.xdist_group("wheel")


def run(cmd, **kw):
    res = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, **kw)
    assert res.returncode == 0, f"{cmd}:\n{res.stdout[-3000:]}\n{res.stderr[-3000:]}"
    return res


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """``(bin folder, work folder)``: the wheel built without warnings and installed
    (with its dependencies) into a fresh venv."""
    tmp = tmp_path_factory.mktemp("wheel")
    built = run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-w", tmp / "dist", ROOT], cwd=tmp)
    assert "warning" not in (built.stdout + built.stderr).lower(), built.stdout + built.stderr
    wheels = list((tmp / "dist").glob("epahrs-*.whl"))
    assert len(wheels) == 1
    run([sys.executable, "-m", "venv", tmp / "venv"])
    bin_ = tmp / "venv" / "bin"
    run([bin_ / "python", "-m", "pip", "install", "--quiet", wheels[0]])
    work = tmp / "work"
    work.mkdir()
    return bin_, work


def env(work):
    return {**os.environ, "EPAHRS_CACHE": str(work / "cache")}


def test_installed_package_is_not_the_checkout(installed):
    bin_, work = installed
    res = run([bin_ / "python", "-c", "import epahrs; print(epahrs.__file__)"], cwd=work)
    assert "site-packages" in res.stdout and not res.stdout.startswith(ROOT)


@pytest.mark.skipif(not shutil.which("cc"), reason="needs a C compiler")
def test_run_with_the_c_engine_from_the_installed_package(installed):
    bin_, work = installed
    n = 300
    t = np.arange(n) * 0.01
    cols = np.column_stack([t, np.zeros((n, 3)), np.tile([0, 0, 9.81], (n, 1)), np.tile([0.0, 20.0, -40.0], (n, 1))])
    np.savetxt(work / "log.csv", cols, delimiter=",", header="t,gyr_x,gyr_y,gyr_z,acc_x,acc_y,acc_z,mag_x,mag_y,mag_z",
               comments="", fmt="%.6g")
    res = run([bin_ / "epahrs", "run", "--input", "log.csv", "--output", "est.csv"], cwd=work, env=env(work))
    assert "c engine" in res.stdout
    est = np.loadtxt(work / "est.csv", delimiter=",", skiprows=1)
    # still and level in ENU, the field's horizontal part along body y: the identity
    assert est.shape == (n, 21) and np.abs(est[:, 1:5] - [1, 0, 0, 0]).max() <= 1e-9


@pytest.mark.skipif(not (shutil.which("cmake") and shutil.which("make")), reason="needs cmake and make")
def test_generate_from_the_installed_package_builds_with_cmake_and_make(installed):
    bin_, work = installed
    run([bin_ / "epahrs", "generate", "--out", "gen"], cwd=work, env=env(work))
    run(["cmake", "-S", work / "gen", "-B", work / "cmake-build"], cwd=work)
    run(["cmake", "--build", work / "cmake-build"], cwd=work)
    assert list((work / "cmake-build").glob("libepahrs.a"))
    run(["make", "-C", work / "gen", "-s"], cwd=work)
    assert (work / "gen" / "build" / "epahrs_harness_double").is_file()


@pytest.mark.skipif(not (shutil.which("cc") and shutil.which("make")), reason="needs a C compiler and make")
def test_a_model_file_with_the_installed_package(installed):
    """A model file of the user's, outside the checkout: run on a log and generated."""
    bin_, work = installed
    shutil.copy(os.path.join(ROOT, "examples", "huber_accelerometer.py"), work / "my_model.py")
    n = 200
    t = np.arange(n) * 0.01
    cols = np.column_stack([t, np.zeros((n, 3)), np.tile([0, 0, 9.81], (n, 1)), np.tile([0.0, 20.0, -40.0], (n, 1))])
    np.savetxt(work / "log2.csv", cols, delimiter=",", header="t,gyr_x,gyr_y,gyr_z,acc_x,acc_y,acc_z,mag_x,mag_y,mag_z",
               comments="", fmt="%.6g")
    res = run([bin_ / "epahrs", "run", "--model", "my_model.py:model", "--input", "log2.csv", "--output", "m.csv"],
              cwd=work, env=env(work))
    assert "model huber_accelerometer" in res.stdout
    est = np.loadtxt(work / "m.csv", delimiter=",", skiprows=1)
    assert est.shape == (n, 8) and np.abs(est[:, 1:5] - [1, 0, 0, 0]).max() <= 1e-9  # as above
    assert open(work / "m.csv").readline().strip() == "t,qw,qx,qy,qz,a_0,a_1,a_2"
    run([bin_ / "epahrs", "generate", "--model", "my_model.py:model", "--out", "gm"], cwd=work, env=env(work))
    run(["make", "-C", work / "gm", "-s"], cwd=work)
    assert (work / "gm" / "build" / "libhuber_accelerometer_float.a").is_file()  # C names carry the model's
