"""The generated C: up to date, strict-clean, equal to its CasADi source and to the
IPOPT reference, safe on bad input, sanitizer-clean, and running on Cortex-M."""

import filecmp
import functools
import os
import re
import shutil
import subprocess

import numpy as np
import pytest

from epahrs import Estimator, preset
from epahrs.codegen.torque import generate_torque
from epahrs.codegen.build import build_kernels_for_casadi
from epahrs.engines.clib import external_kernel
from epahrs.evaluation import metrics
from epahrs.data import scenarios
from epahrs.evaluation.methods import make_ours, run_c, run_epahrs, scenario_config
from epahrs.models.default import model, params_of
from epahrs.engines import ModelEstimator
from epahrs.codegen.generate import KERNELS, PER_SAMPLE, generate
from epahrs.codegen.build import build as build_model
from epahrs.codegen.staging import stage

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
GEN = os.path.join(ROOT, "generated_c")
TORQUE = os.path.join(ROOT, "generated_torque")


def build(real, src=GEN):
    """The built-in model's library compiled from ``src`` (the committed ``generated_c/``)."""
    return build_model(model, real, src)
WARN = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic"]


@functools.lru_cache(maxsize=None)
def scenario(name):
    return scenarios.scenario(name)


@functools.lru_cache(maxsize=None)
def ipopt_reference(name):
    """The built-in Python estimator (its own formulation, ``symbolic/``) with IPOPT."""
    return run_epahrs(scenario(name), "scenarios", "ipopt")


def differences(ref, other):
    """Max differences of q, a and bias of two runs (``methods.Estimates``), and the
    worst attitude angle."""
    out = {f"max_{name}_diff": float(np.abs(getattr(other, field) - getattr(ref, field)).max())
           for name, field in (("quat", "q"), ("accel", "a"), ("bias", "bias"))}
    out["max_angle_diff_deg"] = float(metrics.error_angles(other.q, ref.q)[0].max())
    return out


def _committed(folder):
    return sorted(os.path.relpath(os.path.join(d, f), folder)
                  for d, _, fs in os.walk(folder) for f in fs if "build" not in os.path.relpath(d, folder).split(os.sep))


@pytest.mark.parametrize("folder,write", [(GEN, lambda out: generate(model, out)), (TORQUE, generate_torque)])
def test_generated_c_is_what_the_generator_writes(folder, write, tmp_path):
    """``generated_c/`` is the built-in model file's library (``epahrs generate``, the
    same as ``epahrs generate --model epahrs/models/default.py:model``), and
    ``generated_torque/`` the torque estimator's."""
    out = tmp_path / "out"
    files = write(str(out))
    assert _committed(folder) == files
    _, mismatch, errors = filecmp.cmpfiles(folder, out, files, shallow=False)
    assert mismatch == [] and errors == []


def test_generate_refuses_to_wipe_a_foreign_folder(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(ValueError, match="refusing to replace"):
        generate(model, str(tmp_path))
    assert (tmp_path / "notes.txt").read_text() == "mine"


COMPILERS = [c for c in ("gcc", "clang") if shutil.which(c)]


@pytest.mark.parametrize("cc", COMPILERS)
@pytest.mark.parametrize("real", ["double", "float"])
def test_compiles_strict(cc, real, tmp_path):
    flags = WARN + ["-O2", "-I" + os.path.join(GEN, "include"), "-I" + os.path.join(GEN, "src")]
    if real == "float":
        flags += ["-DEPAHRS_FLOAT", "-Wdouble-promotion"]
    torque = ["-I" + os.path.join(TORQUE, "include"), "-I" + os.path.join(TORQUE, "src")]
    for folder, src in ((GEN, "src/epahrs.c"), (GEN, f"src/epahrs_kernels_{real}.c"), (GEN, "harness/epahrs_harness.c"),
                        (TORQUE, "src/epahrs_torque.c"),
                        (TORQUE, f"src/epahrs_torque_kernels_{real}.c")):
        res = subprocess.run([cc, *flags, *torque, "-c", os.path.join(folder, src), "-o", str(tmp_path / "x.o")],
                             capture_output=True, text=True)
        assert res.returncode == 0, res.stderr


@pytest.mark.parametrize("name", ["paper-sim", "paper-exp"])
def test_kernels_equal_their_casadi_functions(name):
    """Each kernel of ``generated_c/`` (double), loaded back with casadi.external,
    against the CasADi Function it was generated from (``codegen.staging``, ``derive``),
    on the inputs of the model's Python run (every third sample without a magnetometer
    reading) at its first 100 samples (the convergence from the start's error) and
    every 7th after (both kinds of sample; a kernel unlike its Function differs at
    any sample): the update's chain (constants, measure, each Gauss-Newton
    step, correct; at a sample without a magnetometer reading also the kernels written
    for it, against the same Functions), the gyro bridge, and at every 97th sample init (with and without a
    magnetometer), init_state, init_attitude and the Euler angles."""
    lib = build_kernels_for_casadi(GEN)
    staged, built = stage(model), model.build()
    fns = {k: staged[k] if k in staged.functions else built[k] for k in (*KERNELS, "propagate")}
    pairs = {k: (f, external_kernel(f.name(), lib)) for k, f in fns.items()}
    for k in PER_SAMPLE:  # the kernels written for mag_ok 0, against the 9D Functions
        pairs[k + "_imu"] = (fns[k], external_kernel(fns[k + "_imu"].name(), lib))
    scn = scenario(name)
    rec = scn.recording
    est = ModelEstimator(model, params=params_of(scenario_config("scenarios", rec))).init(q=scn.q0_est, h=rec.h)
    worst = 0.0

    def check(kernel, values):
        nonlocal worst
        py, c = pairs[kernel]
        args = {n: values[n] for n in py.name_in()}
        outs, c_outs = py.call(args), c.call(args)
        for n in py.name_out():
            worst = max(worst, float(np.abs(np.array(outs[n]) - np.array(c_outs[n])).max()))
        return {n: np.array(v).ravel() for n, v in outs.items()}

    for k in range(1, len(rec.t)):
        mag = rec.mag[k] if k % 3 else None  # every third sample without a magnetometer reading
        if k >= 100 and k % 7:
            est.update(rec.gyr[k], rec.acc[k], mag, rec.dt)
            continue
        v = dict(x_prev=est.x, s_prev=est.s, gyr=rec.gyr[k], acc=rec.acc[k], mag=np.zeros(3) if mag is None else mag,
                 mag_ok=float(mag is not None), dt=rec.dt, h=est.h, p=est.params)
        check("propagate", v)
        v.update(check("constants", v))
        for imu in ("", "_imu") if mag is None else ("",):
            u = {**v, **check("measure" + imu, v)}
            u["x"] = u["xhat"]
            for _ in range(int(est.params[[p.name for p in model.parameters].index("solve_max_iter")])):
                u["x"] = check("step" + imu, u)["x_next"]
            check("correct" + imu, u)
        est.update(rec.gyr[k], rec.acc[k], mag, rec.dt)
    for k in range(0, len(rec.t), 97):
        v = dict(acc=rec.acc[k], mag=rec.mag[k] if k % 2 else np.zeros(3), mag_ok=float(k % 2), x=est.x, q=rec.q[k],
                 h=est.h, p=est.params)
        for kernel in ("init", "init_state", "init_attitude", "euler"):
            check(kernel, v)
    print(f"{name}: max |C − CasADi| per output {worst:.1e}")
    assert worst <= 1e-12


@pytest.mark.parametrize("name", ["paper-sim", "paper-exp"])
def test_c_whole_run_matches_ipopt_and_float_matches_double(name):
    lib_d, lib_f = build("double"), build("float")
    ref = ipopt_reference(name)
    double = run_c(scenario(name), "scenarios", "double", lib=lib_d)
    single = run_c(scenario(name), "scenarios", "float", lib=lib_f)
    py = run_epahrs(scenario(name), "scenarios", "embedded")
    d_ref, d_float = differences(ref, double), differences(double, single)
    d_py = differences(py, double)
    print(f"{name}: C double vs IPOPT {d_ref['max_angle_diff_deg']:.1e}°; vs Python {d_py['max_quat_diff']:.1e}; "
          f"float vs double {d_float['max_quat_diff']:.1e} ({d_float['max_angle_diff_deg']:.1e}°)")
    assert d_py["max_quat_diff"] <= 1e-12  # the same kernels and the same solver loop
    assert d_ref["max_angle_diff_deg"] <= 0.01  # the bound the C keeps (measured: docs/generated-c.md)
    assert d_float["max_quat_diff"] <= 2e-4 and d_float["max_angle_diff_deg"] <= 0.05


@pytest.mark.parametrize("config,bound", [(preset("paper", prediction="spline"), 1e-10),
                                          (preset("paper"), 1e-10), (preset("default", frame="NED"), 1e-12)])
def test_c_run_matches_python_with_the_spline_and_the_inertial_low_pass(config, bound):
    """The branches the scenarios preset does not take: the spline prediction (the
    paper's literal reading), the paper's weights, and the accelerometer low-passed in
    N (default: epahrs.c calls epahrs_kernel_inertial only when acc_lowpass_tau is
    finite, as the Python estimator does). The spline's extrapolation
    ``2 x_k − x_{k−1}`` amplifies rounding. paper-sim's first 20 s: the convergence from
    90° and the tracking after it (a branch computed otherwise differs at once)."""
    scn = scenarios.paper_sim(duration=20.0)
    c = run_c(scn, config, "double", lib=build("double"))
    py = run_epahrs(scn, config, "embedded")
    d = differences(py, c)
    print(f"{config}: C vs Python {d['max_quat_diff']:.1e} (q), {d['max_accel_diff']:.1e} (a)")
    assert d["max_quat_diff"] <= bound and d["max_accel_diff"] <= 100 * bound


def test_c_init_and_getters_match_python():
    """The C's init against the built-in model's Python run and the Python estimator:
    the state, the signals, the Euler angles."""
    acc, mag = np.array([0.3, -0.2, -9.7]), np.array([20.0, 5.0, 38.0])
    c = make_ours(preset("scenarios"), "c", "double", lib=build("double")).init(acc=acc, mag=mag)
    py = ModelEstimator(model, params=params_of(preset("scenarios"))).init(acc=acc, mag=mag)
    builtin = Estimator("scenarios", solver="embedded").init(acc=acc, mag=mag)
    assert np.abs(c.estimate - py.x).max() <= 1e-12 and np.abs(np.array(c.state.s[:]) - py.s).max() <= 1e-12
    assert np.abs(c.estimate - builtin.estimate).max() <= 1e-12
    assert np.abs(c.euler - builtin.euler).max() <= 1e-12 and np.abs(c.signal("bias") - builtin.bias).max() == 0


@pytest.mark.parametrize("scale", [1e-159, 1e-300, 1e300])
def test_c_init_attitude_takes_the_direction_of_any_finite_nonzero_q_and_h(scale):
    """``epahrs_init_attitude`` normalises ``q`` and ``h`` scaled by their largest
    component: a quaternion or field of norm 1e-300 or 1e300 (whose squares under- or
    overflow) starts at its direction, as the fuzzer asks."""
    q, h = np.array([0.5, -0.5, 0.5, 0.5]), np.array([0.6, 0.0, 0.8])
    c = make_ours(preset("scenarios"), "c", "double", lib=build("double")).init(q=scale * q, h=scale * h)
    assert np.abs(c.quaternion - q).max() <= 1e-15 and np.abs(np.array(c.state.h[:]) - h).max() <= 1e-15


@pytest.mark.parametrize("field,index", [("gyr", 0), ("acc", 1), ("mag", 2)])
def test_c_rejects_bad_samples_and_keeps_its_state(field, index):
    c = make_ours(preset("scenarios"), "c", "double", lib=build("double")).init(acc=[0, 0, -9.8], mag=[1, 0, 1])
    good = [np.array([0.01, 0.0, 0.0]), np.array([0, 0, -9.8]), np.array([1.0, 0, 1])]
    c.update(*good, 0.01)
    before = bytes(c.state)
    for bad in ([np.nan, 0, 0], [0, np.inf, 0]) + (([0, 0, 0],) if index else ()):
        args = list(good)
        args[index] = np.array(bad, dtype=float)
        with pytest.raises(ValueError, match="C status -[234]"):
            c.update(*args, 0.01)
        assert bytes(c.state) == before
    for dt in (0.0, -1.0, np.nan):
        with pytest.raises(ValueError, match="C status -5"):
            c.update(*good, dt)
        assert bytes(c.state) == before


def write_samples(path, rec):
    rows = np.hstack([rec.gyr, rec.acc, rec.mag, np.full((len(rec.t), 1), rec.dt)])
    np.savetxt(path, rows, delimiter=",", fmt="%.17g",
               header="gyr_x,gyr_y,gyr_z,acc_x,acc_y,acc_z,mag_x,mag_y,mag_z,dt", comments="")


@pytest.mark.skipif(not shutil.which("gcc"), reason="gcc not installed")
def test_sanitized_harness_runs_both_scenarios(tmp_path):
    """ASan + UBSan build of the harness on both scenarios: exit 0, no report, and
    the same estimates as the library loaded through ctypes."""
    work = tmp_path / "gen"
    shutil.copytree(GEN, work, ignore=shutil.ignore_patterns("build"))
    res = subprocess.run(["make", "-s", "sanitize"], cwd=work, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    for name in ("paper-sim", "paper-exp"):
        scn = scenario(name)
        rec = scn.recording
        write_samples(tmp_path / "in.csv", rec)
        args = ["--scenarios", "--q0", *(f"{v:.17g}" for v in scn.q0_est), "--h", *(f"{v:.17g}" for v in rec.h)]
        with open(tmp_path / "in.csv") as fin:
            run = subprocess.run([str(work / "build" / "epahrs_harness_sanitize"), *args], stdin=fin,
                                 capture_output=True, text=True)
        assert run.returncode == 0 and run.stderr == "", run.stderr
        out = np.loadtxt(run.stdout.splitlines(), delimiter=",")
        assert out.shape == (len(rec.t), model.nx + model.build().ns + 1) and np.all(out[:, -1] == 0)
        q = run_c(scn, "scenarios", "double", lib=build("double")).q
        assert np.abs(out[:, 0:4] - q).max() <= 1e-12


ARM = shutil.which("arm-none-eabi-gcc") and shutil.which("qemu-system-arm")


@pytest.mark.skipif(not ARM, reason="arm-none-eabi-gcc or qemu-system-arm not installed "
                                    "(apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm)")
@pytest.mark.parametrize("target,machine", [("m4f", "mps2-an386"), ("m0", "microbit")])
def test_cortex_m_example_under_qemu_matches_host(target, machine, tmp_path):
    work = tmp_path / "gen"
    shutil.copytree(GEN, work, ignore=shutil.ignore_patterns("build"))
    ex = work / "examples" / "cortex-m"
    res = subprocess.run(["make", "-s", target, "host"], cwd=ex, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    qemu = subprocess.run(["qemu-system-arm", "-M", machine, "-nographic", "-semihosting", "-kernel",
                           str(ex / "build" / f"example_{target}.elf")], capture_output=True, text=True, timeout=300)
    host = subprocess.run([str(ex / "build" / "example_host")], capture_output=True, text=True)
    assert qemu.returncode == 0 and host.returncode == 0, qemu.stdout + qemu.stderr
    lines_q, lines_h = qemu.stdout.split(), host.stdout.split()
    assert qemu.stdout.strip().endswith("done 100") and len(lines_q) == len(lines_h)
    got = np.array([int(v) for v in qemu.stdout.split() if v.lstrip("-").isdigit()])
    want = np.array([int(v) for v in host.stdout.split() if v.lstrip("-").isdigit()])
    assert np.abs(got - want).max() <= 100  # quaternion × 1e7: float tolerance 1e-5
    nm = subprocess.run(["arm-none-eabi-nm", "-u", str(ex / "build" / f"example_{target}.elf")],
                        capture_output=True, text=True).stdout
    assert "__aeabi_d" not in nm
    # the estimator's objects themselves: no double arithmetic at all
    flags = {"m4f": ["-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard"],
             "m0": ["-mcpu=cortex-m0", "-mthumb"]}[target]
    for src in ("src/epahrs.c", "src/epahrs_kernels_float.c"):
        obj = tmp_path / "o.o"
        subprocess.run(["arm-none-eabi-gcc", *flags, *WARN, "-Wdouble-promotion", "-Os", "-DEPAHRS_FLOAT",
                        "-I" + str(work / "include"), "-c", str(work / src), "-o", str(obj)], check=True)
        undefined = subprocess.run(["arm-none-eabi-nm", "-u", str(obj)], capture_output=True, text=True).stdout
        assert "__aeabi_d" not in undefined and " sqrt\n" not in undefined
        # from libm only sqrtf: fabs, copysign and the min/max ternaries are inlined
        libm = {name for name in re.findall(r"U (\w+)", undefined)
                if not name.startswith(("__aeabi_", "epahrs_kernel_")) and name not in ("memcpy", "memset")}
        assert libm <= {"sqrtf"}, libm


@pytest.mark.skipif(not shutil.which("cmake"), reason="cmake not installed")
@pytest.mark.parametrize("single", ["OFF", "ON"])
def test_cmake_builds_the_library(single, tmp_path):
    """The CMakeLists.txt a firmware project would add_subdirectory()."""
    res = subprocess.run(["cmake", "-S", GEN, "-B", str(tmp_path), f"-DEPAHRS_FLOAT={single}",
                          "-DCMAKE_C_FLAGS=-Wall -Wextra -Werror -pedantic"], capture_output=True, text=True)
    assert res.returncode == 0, res.stdout + res.stderr
    res = subprocess.run(["cmake", "--build", str(tmp_path)], capture_output=True, text=True)
    assert res.returncode == 0, res.stdout + res.stderr
    assert (tmp_path / "libepahrs.a").exists()
