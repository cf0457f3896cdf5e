"""The package as a user installs it: a wheel built from the checkout, installed into a
fresh virtual environment, run from a folder outside the checkout."""

import ast
import glob
import importlib.metadata
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import zipfile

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
    """``(bin folder, work folder)``: the wheel built without warnings and installed into
    a fresh venv. Its dependencies are the test environment's, seen through a ``.pth``
    file (installing casadi, scipy and matplotlib again took a minute), and ``pip
    check`` holds the wheel's requirements against them; the checkout is not on the
    path (the test environment's editable install is a ``.pth`` of its own, which Python
    reads only in a site folder)."""
    tmp = tmp_path_factory.mktemp("wheel")
    built = run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-w", tmp / "dist", ROOT], cwd=tmp)
    assert "warning" not in (built.stdout + built.stderr).lower(), built.stdout + built.stderr
    wheels = list((tmp / "dist").glob("epahrs-*.whl"))
    assert len(wheels) == 1
    run([sys.executable, "-m", "venv", tmp / "venv"])
    bin_ = tmp / "venv" / "bin"
    site = run([bin_ / "python", "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"]).stdout.strip()
    ours = {sysconfig.get_paths()[k] for k in ("purelib", "platlib")}
    with open(os.path.join(site, "test_dependencies.pth"), "w") as fh:
        fh.write("\n".join(sorted(ours)) + "\n")
    run([bin_ / "python", "-m", "pip", "install", "--quiet", "--no-deps", wheels[0]])
    run([bin_ / "python", "-m", "pip", "check"])
    work = tmp / "work"
    work.mkdir()
    return bin_, work, wheels[0]


def _name(requirement):
    return re.sub(r"[-_.]+", "-", re.match(r"[A-Za-z0-9_.-]+", requirement).group(0)).lower()


def test_the_wheel_requires_what_the_package_imports(installed):
    """Every import of the package (by the AST, function-local ones too) is Python's own
    or a distribution the wheel requires: at the top of a module, a requirement of every
    install; inside a function, of every install or of an extra (``bench``). What the
    environment shares with the venv cannot hide a requirement left out."""
    wheel = installed[2]
    with zipfile.ZipFile(wheel) as zf:
        meta = zf.read(next(n for n in zf.namelist() if n.endswith(".dist-info/METADATA"))).decode()
    always, extra = set(), set()
    for line in meta.splitlines():
        if line.startswith("Requires-Dist:"):
            req = line.split(":", 1)[1].strip()
            (extra if "extra ==" in req else always).add(_name(req))
    dists = {mod: {_name(d) for d in names} for mod, names in importlib.metadata.packages_distributions().items()}
    missing = []
    for path in glob.glob(os.path.join(ROOT, "epahrs", "**", "*.py"), recursive=True):
        tree = ast.parse(open(path).read())
        top = {id(n) for n in tree.body}
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                mods = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and not node.level:
                mods = [node.module]
            else:
                continue
            for mod in {m.split(".")[0] for m in mods} - set(sys.stdlib_module_names) - {"epahrs"}:
                allowed = always if id(node) in top else always | extra
                if not dists.get(mod, {mod}) & allowed:
                    missing.append(f"{os.path.relpath(path, ROOT)}:{node.lineno} imports {mod}")
    assert not missing, missing


def env(work):
    return {**os.environ, "EPAHRS_CACHE": str(work / "cache")}


def test_installed_package_is_not_the_checkout(installed):
    bin_, work, _ = installed
    res = run([bin_ / "python", "-c", "import epahrs; print(epahrs.__file__)"], cwd=work)
    assert "site-packages" in res.stdout and not res.stdout.startswith(ROOT)


@pytest.mark.skipif(not shutil.which("cc"), reason="needs a C compiler")
def test_run_with_the_c_engine_from_the_installed_package(installed):
    bin_, work, _ = installed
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
    bin_, work, _ = installed
    run([bin_ / "epahrs", "generate", "--out", "gen"], cwd=work, env=env(work))
    run(["cmake", "-S", work / "gen", "-B", work / "cmake-build"], cwd=work)
    run(["cmake", "--build", work / "cmake-build"], cwd=work)
    assert list((work / "cmake-build").glob("libepahrs.a"))
    run(["make", "-C", work / "gen", "-s"], cwd=work)
    assert (work / "gen" / "build" / "epahrs_harness_double").is_file()


@pytest.mark.skipif(not (shutil.which("cc") and shutil.which("make")), reason="needs a C compiler and make")
def test_a_model_file_with_the_installed_package(installed):
    """A model file of the user's, outside the checkout: run on a log and generated."""
    bin_, work, _ = installed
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
