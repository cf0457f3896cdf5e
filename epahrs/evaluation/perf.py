"""``epahrs perf``: what one ``epahrs_update`` costs, and how close it stays to IPOPT.

Counts are of tracking updates at a steady ``dt``: the first update (and any with a
new ``dt``) also computes what depends only on ``dt`` and the config (the per-sample
weights and decays, ``NAME_kernel_constants``), reported apart, and so is an update
whose ``dt`` changes every time (a jittery clock).

- x86-64 instructions: ``valgrind --tool=callgrind --toggle-collect=epahrs_update`` on
  the host build of ``examples/cortex-m/bench.c`` (gcc -O2, double and float), the
  difference of two runs (20 and 10 updates after the first); the same of
  ``epahrs_update_imu`` (a sample without a magnetometer reading, 6D).
- x86-64 wall time: the median over several runs of a long batch (``paper-sim``, from
  the true attitude, no start-up ramp, as ``bench.c``) through the compiled library
  (``timing.c``, gcc -O2, double); in the same run VQF's compiled ``updateBatch`` on
  the same samples, so the ratio is measured side by side.
- Cortex-M4F and M0 instructions (float, ``-Os``): ``bench.c`` under
  ``qemu-system-arm`` with one instruction per translation block and an execution
  trace; the instructions between the last two calls of ``epahrs_bench_mark`` are
  counted, and the first update's between the first two (a trace takes seconds);
  :func:`arm_profile` (``epahrs perf --profile m0``) charges each traced instruction
  to its function.
- Flash: the library's code and constants linked into a program that calls
  ``config_default``, ``init_attitude`` and ``update`` (and one that calls ``update``
  alone), ``--gc-sections``, by ``arm-none-eabi-nm -S``; and the whole library (every
  entry point) by ``arm-none-eabi-size``.
- RAM: the state struct and the update's peak stack (``-fstack-usage``: the update's
  frame plus the largest kernel's), float build on M4F.
- Attitude: the generated C (double) against the IPOPT-reference run on both
  scenarios (and on BROAD trials with ``data``).

Instruction counts and sizes are repeatable: the same sources built by the same tools
give the same numbers. Each is kept in the per-user cache by the hash of what decides
it (:func:`counted`), so a library is measured once; wall times are measured every time.

``bench.c`` starts at the true attitude, every other block at 0, ``timing.c`` at the
true attitude (``init_attitude``). The same measurements run on the built-in library
generated with the generic step (``epahrs perf --step generic``) and on any model's
(``epahrs perf --model``).
"""

from __future__ import annotations

import bisect
import collections
import contextlib
import ctypes
import functools
import glob
import hashlib
import inspect
import itertools
import json
import os
import re
import shutil
import statistics
import tempfile
import time

import numpy as np

from ..codegen.text import api_prefix, c_prefixed
from ..codegen.build import cache_dir, package_digest, run_tool

M4F = ["-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard"]
M0 = ["-mcpu=cortex-m0", "-mthumb"]
UPDATES = {"m4f": 10, "m0": 3}
MACHINES = {"m4f": "mps2-an386", "m0": "microbit"}
TIMING_REPEATS = 7
HERE = os.path.dirname(os.path.abspath(__file__))


def folder_digest(folder):
    """A hash of the files under ``folder`` by their paths in it and contents (what the
    measurements build into, ``build/`` folders, left out)."""
    digest = hashlib.sha256()
    for where, dirs, names in os.walk(folder):
        dirs[:] = sorted(d for d in dirs if d != "build")
        for name in sorted(names):
            path = os.path.join(where, name)
            with open(path, "rb") as fh:
                digest.update(os.path.relpath(path, folder).encode() + b"\0" + fh.read())
    return digest.hexdigest()


@functools.lru_cache(maxsize=None)
def tool_version(tool):
    """The first line of ``tool --version``."""
    return run_tool([tool, "--version"]).stdout.splitlines()[0]


def counted(*tools):
    """A repeatable figure of a generated library (``fn(gen, ...)``: instructions under
    callgrind or QEMU, bytes): computed once for each content of ``gen``, arguments,
    package (:func:`~epahrs.codegen.build.package_digest`, which holds these
    measurements' flags) and ``tools``' versions, and kept in the cache's
    ``measurements/`` under the hash of them all."""
    def wrap(fn):
        signature = inspect.signature(fn)

        @functools.wraps(fn)
        def measured(gen, *args, **kw):
            bound = signature.bind(gen, *args, **kw)
            bound.apply_defaults()
            given = {k: v for k, v in bound.arguments.items() if k != "gen"}
            key = json.dumps([fn.__name__, given, folder_digest(gen), package_digest(),
                              [tool_version(t) for t in tools]])
            path = os.path.join(cache_dir(), "measurements", hashlib.sha256(key.encode()).hexdigest()[:24] + ".json")
            if os.path.isfile(path):
                with open(path) as fh:
                    value = json.load(fh)
                return tuple(value) if isinstance(value, list) else value
            value = fn(gen, *args, **kw)
            os.makedirs(os.path.dirname(path), exist_ok=True)
            with open(path + f".{os.getpid()}.tmp", "w") as fh:
                json.dump(value, fh)
            os.replace(path + f".{os.getpid()}.tmp", path)
            return value
        return measured
    return wrap


def kernels_source(gen, real):
    """``src/NAME_kernels_REAL.c`` of a generated library: the built-in model's
    ``epahrs_kernels_REAL.c`` or a toolkit model's (the torque estimator's aside)."""
    found = [f for f in glob.glob(os.path.join(gen, "src", f"*_kernels_{real}.c")) if "torque" not in f]
    if len(found) != 1:
        raise ValueError(f"{gen}: expected one estimator kernel source for {real}, found {found}")
    return found[0]


#: The variants of ``bench.c`` besides the plain one: ``{name: its -D flag}``.
VARIANTS = {"new_dt": "-DBENCH_NEW_DT", "imu": "-DBENCH_IMU"}


def _callgrind_update(gen, real, updates, imu=False):
    """Instructions in all ``epahrs_update`` calls of ``bench.c`` (``updates`` + 1; with
    ``imu``, its ``epahrs_update_imu`` calls)."""
    ex = os.path.join(gen, "examples", "cortex-m")
    exe = os.path.join(ex, "build", f"bench_host_{real}_{updates}{'_imu' if imu else ''}")
    os.makedirs(os.path.dirname(exe), exist_ok=True)
    api = api_prefix(gen)
    flags = ([f"-D{api.upper()}_FLOAT"] if real == "float" else []) + ([VARIANTS["imu"]] if imu else [])
    run_tool(["cc", "-std=c99", "-O2", *flags, f"-DBENCH_UPDATES={updates}", "-I" + os.path.join(gen, "include"),
          "-I" + os.path.join(gen, "src"), "-I" + ex, os.path.join(ex, "bench.c"),
          os.path.join(gen, "src", f"{api}.c"), kernels_source(gen, real), "-lm", "-o", exe])
    out = exe + ".callgrind"
    run_tool(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}",
              f"--toggle-collect={api}_update{'_imu' if imu else ''}", exe])
    with open(out) as fh:
        return int(re.search(r"^(?:summary|totals): (\d+)", fh.read(), re.M).group(1))


@counted("cc", "valgrind")
def x86_instructions(gen, real, updates=10, imu=False):
    """Steady instructions per update: the difference between ``2·updates`` and
    ``updates`` tracking updates after the first (which also computes its ``dt``'s
    constants); with ``imu``, per ``epahrs_update_imu``."""
    return (_callgrind_update(gen, real, 2 * updates, imu) - _callgrind_update(gen, real, updates, imu)) / updates


def _bench_elf(gen, target, variant=None):
    """``bench.c`` for ``target``; a ``variant`` of :data:`VARIANTS` (``new_dt``: a
    ``dt`` that changes at every update; ``imu``: ``epahrs_update_imu``) built apart
    (``bench_TARGET_VARIANT.elf``)."""
    ex = os.path.join(gen, "examples", "cortex-m")
    elf = os.path.join(ex, "build", f"bench_{target}.elf")
    flags = f"-Os -ffunction-sections -fdata-sections -D{api_prefix(gen).upper()}_FLOAT -DBENCH_UPDATES={UPDATES[target]}"
    if not variant:
        run_tool(["make", "-s", f"build/bench_{target}.elf", f"ARMFLAGS={flags}"], cwd=ex)
        return elf
    if os.path.exists(elf):
        os.remove(elf)  # make would keep it: it was built without the flag
    run_tool(["make", "-s", f"build/bench_{target}.elf", f"ARMFLAGS={flags} {VARIANTS[variant]}"], cwd=ex)
    out = os.path.join(ex, "build", f"bench_{target}_{variant}.elf")
    os.replace(elf, out)
    return out


def _trace(elf, target, tmp):
    """The QEMU execution trace of ``elf`` (one line per instruction) and the address
    of ``epahrs_bench_mark``."""
    mark = run_tool(["arm-none-eabi-nm", elf]).stdout
    addr = int(re.search(r"^([0-9a-f]+) T \w+_bench_mark$", mark, re.M).group(1), 16) & ~1
    trace = os.path.join(tmp, "trace.log")
    run_tool(["qemu-system-arm", "-M", MACHINES[target], "-nographic", "-semihosting", "-singlestep",
              "-d", "exec,nochain", "-D", trace, "-kernel", elf], timeout=600)
    return trace, addr


def arm_instructions(gen, target, first=False, new_dt=False, imu=False):
    """Instructions per tracking update on ``target`` (the ``UPDATES`` after the first,
    between the last two marks of ``bench.c``); with ``first``, ``(steady, first)``:
    also the first update's, which computes the constants of its ``dt``. With
    ``new_dt``, every update has a ``dt`` of its own (a jittery clock); with ``imu``,
    ``epahrs_update_imu`` on the samples without their magnetometer reading."""
    steady, first_update = _arm_counts(gen, target, "new_dt" if new_dt else "imu" if imu else None)
    return (steady, first_update) if first else steady


@counted("arm-none-eabi-gcc", "qemu-system-arm")
def _arm_counts(gen, target, variant):
    """``(steady, first)`` instructions of :func:`arm_instructions` for ``bench.c``'s
    ``variant``."""
    elf = _bench_elf(gen, target, variant)
    with tempfile.TemporaryDirectory() as tmp:
        trace, addr = _trace(elf, target, tmp)
        lines = run_tool(["grep", "-n", "-m3", f"/{addr:08x}/", trace]).stdout.splitlines()
    marks = [int(line.split(":")[0]) for line in lines[:3]]
    return (marks[2] - marks[1] - 1) / UPDATES[target], marks[1] - marks[0] - 1


#: The soft-float arithmetic routines of libgcc (and libm's square root) whose calls
#: :func:`arm_profile` counts as operations of the caller.
SOFT_FLOAT_ARITHMETIC = ("__aeabi_fmul", "__aeabi_fadd", "__aeabi_fsub", "__aeabi_fdiv", "sqrtf")


def library_routine(name):
    """A routine of libgcc or libc (soft float, ``sqrtf``, ``memcpy``), not of the library."""
    return name.startswith("__") or name in ("sqrtf", "memcpy", "memset")


def arm_profile(gen, target="m0"):
    """Where a tracking update's instructions go on ``target``, per update:
    ``{"functions": {name: instructions}, "calls": {name: calls}, "owners": {name:
    instructions}, "operations": {name: {routine: calls}}}``. ``owners`` charges the
    library routines (soft float, ``sqrtf``, ``memcpy``) to the function of the library
    that called them; ``operations`` counts the calls of :data:`SOFT_FLOAT_ARITHMETIC`
    each function of the library makes (not the calls between library routines)."""
    elf = _bench_elf(gen, target)
    starts = []
    for line in run_tool(["arm-none-eabi-nm", "-n", elf]).stdout.splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[1] in "tT":
            starts.append((int(parts[0], 16) & ~1, parts[2]))
    starts.sort()
    addrs, names = [a for a, _ in starts], dict(starts)
    functions, calls, owners = collections.Counter(), collections.Counter(), collections.Counter()
    operations = collections.Counter()
    at = re.compile(r"/([0-9a-f]{8})/")
    with tempfile.TemporaryDirectory() as tmp:
        trace, mark = _trace(elf, target, tmp)
        seen, owner, previous = 0, None, None
        with open(trace) as fh:
            for line in fh:
                m = at.search(line)
                if not m:
                    continue
                a = int(m.group(1), 16)
                if a == mark:
                    seen += 1
                    if seen == 3:
                        break
                    continue
                if seen != 2:
                    continue
                name = starts[bisect.bisect_right(addrs, a) - 1][1]
                functions[name] += 1
                calls[names.get(a)] += a in names
                if names.get(a) in SOFT_FLOAT_ARITHMETIC and not (previous and library_routine(previous)):
                    operations[(owner, names[a])] += 1
                if not library_routine(name):
                    owner = name
                owners[owner] += 1
                previous = name
    n = UPDATES[target]
    out = {key: {k: v / n for k, v in counter.most_common() if k and v}
           for key, counter in (("functions", functions), ("calls", calls), ("owners", owners))}
    by_owner = collections.defaultdict(dict)
    for (who, routine), v in operations.items():
        by_owner[who][routine] = v / n
    out["operations"] = dict(sorted(by_owner.items(), key=lambda item: -sum(item[1].values())))
    return out


def _objects(gen, target, tmp, extra=()):
    """The library's two float objects for ``target``; returns their paths."""
    flags = {"m4f": M4F, "m0": M0}[target]
    objs = []
    api = api_prefix(gen)
    for src in (os.path.join(gen, "src", f"{api}.c"), kernels_source(gen, "float")):
        obj = os.path.join(tmp, f"{target}_{os.path.basename(src)}.o")
        run_tool(["arm-none-eabi-gcc", *flags, "-Os", "-ffunction-sections", f"-D{api.upper()}_FLOAT", *extra,
              "-I" + os.path.join(gen, "include"), "-c", src, "-o", obj], cwd=tmp)
        objs.append(obj)
    return objs


@counted("arm-none-eabi-gcc")
def library_flash(gen, target):
    """``.text`` of the whole library (every entry point and kernel), bytes."""
    with tempfile.TemporaryDirectory() as tmp:
        return sum(int(run_tool(["arm-none-eabi-size", o]).stdout.splitlines()[1].split()[0])
                   for o in _objects(gen, target, tmp))


FLASH_MAINS = {
    "update": "static epahrs_state s; static epahrs_config c; static const epahrs_real v[3] = {0, 0, 1};\n"
              "int main(void) { return epahrs_update(&s, &c, v, v, v, (epahrs_real)0.01); }\n",
    "update_imu": "static epahrs_state s; static epahrs_config c; static const epahrs_real v[3] = {0, 0, 1};\n"
                  "int main(void) { return epahrs_update_imu(&s, &c, v, v, (epahrs_real)0.01); }\n",
    "init_update": "int main(void) { epahrs_config c; epahrs_state s; static const epahrs_real q[4] = {1, 0, 0, 0};\n"
                   "    static const epahrs_real v[3] = {0, 0, 1};\n    epahrs_config_default(&c);\n"
                   "    return epahrs_init_attitude(&s, &c, q, v) || epahrs_update(&s, &c, v, v, v, (epahrs_real)0.01); }\n",
}


@counted("arm-none-eabi-gcc")
def linked_flash(gen, target, what):
    """Bytes of the library's code and constants a program that calls only ``update``
    (``what="update"``), only ``update_imu`` (``"update_imu"``) or ``config_default``,
    ``init_attitude`` and ``update`` (``"init_update"``) links in (``--gc-sections``; libc not counted)."""
    flags = {"m4f": M4F, "m0": M0}[target]
    ex = os.path.join(gen, "examples", "cortex-m")
    startup = os.path.join(ex, "build", f"startup_{target}.o")
    if not os.path.isfile(startup):
        _bench_elf(gen, target)  # its make builds the startup object
    with tempfile.TemporaryDirectory() as tmp:
        own = set()
        for obj in _objects(gen, target, tmp):
            for line in run_tool(["arm-none-eabi-nm", "--defined-only", obj]).stdout.splitlines():
                kind, name = line.split()[-2:]
                if kind.lower() in "tr":
                    own.add(name)
        main = os.path.join(tmp, "main.c")
        api = api_prefix(gen)
        with open(main, "w") as fh:
            fh.write(c_prefixed('#include "epahrs.h"\n' + FLASH_MAINS[what], api))
        elf = os.path.join(tmp, "flash.elf")
        run_tool(["arm-none-eabi-gcc", *flags, "-Os", "-ffunction-sections", "-fdata-sections", f"-D{api.upper()}_FLOAT",
              "-I" + os.path.join(gen, "include"), main, os.path.join(gen, "src", f"{api}.c"),
              kernels_source(gen, "float"), startup,
              "-T", os.path.join(ex, "link.ld"), "-nostartfiles", "--specs=rdimon.specs", "-Wl,--gc-sections",
              "-lm", "-o", elf])
        sizes = run_tool(["arm-none-eabi-nm", "-S", "--defined-only", elf]).stdout.splitlines()
    return sum(int(parts[1], 16) for parts in (line.split() for line in sizes)
               if len(parts) == 4 and parts[2].lower() in "tr" and parts[3] in own)


@counted("arm-none-eabi-gcc")
def ram(gen, target="m4f"):
    """``{state, stack}`` in bytes: ``sizeof(epahrs_state)`` (float) and the update's
    peak stack, its own frame, the larger of its helpers' (``solve``, ``constants``,
    where gcc has not inlined them) and the largest kernel's (``-fstack-usage``)."""
    with tempfile.TemporaryDirectory() as tmp:
        _objects(gen, target, tmp, extra=("-fstack-usage",))
        frames = {}
        for su in glob.glob(os.path.join(tmp, "*.su")):
            with open(su) as fh:
                for line in fh:
                    where, size, _ = line.split("\t")
                    frames[where.rsplit(":", 1)[-1]] = int(size)
    api = api_prefix(gen)
    # gcc inlines CasADi's casadi_fN into the kernel wrappers; count both if not.
    wrappers = max(v for k, v in frames.items() if "_kernel_" in k)
    kernels = max([v for k, v in frames.items() if k.startswith("casadi_f")], default=0)
    state = state_bytes(gen, target)
    helpers = max(frames.get("solve", 0), frames.get("constants", 0))
    return {"state": state, "stack": frames[f"{api}_update"] + helpers + wrappers + kernels}


def state_bytes(gen, target="m4f"):
    """``sizeof`` the library's state struct in the float build for ``target``, read
    from the size of one compiled (``arm-none-eabi-nm -S``)."""
    api = api_prefix(gen)
    with tempfile.TemporaryDirectory() as tmp:
        src, obj = os.path.join(tmp, "state.c"), os.path.join(tmp, "state.o")
        with open(src, "w") as fh:
            fh.write(f'#include "{api}.h"\n{api}_state the_state;\n')
        run_tool(["arm-none-eabi-gcc", *{"m4f": M4F, "m0": M0}[target], f"-D{api.upper()}_FLOAT",
                  "-I" + os.path.join(gen, "include"), "-c", src, "-o", obj], cwd=tmp)
        line = next(ln for ln in run_tool(["arm-none-eabi-nm", "-S", obj]).stdout.splitlines() if "the_state" in ln)
    return int(line.split()[1], 16)


def timing_rows(samples=None):
    """``(rows (N, 10), q0, h)``: ``paper-sim`` from the true attitude, as ``bench.c``."""
    from ..data import scenarios

    rec = scenarios.paper_sim().recording
    n = len(rec.t) if samples is None else samples
    rows = np.hstack([rec.gyr[1:n], rec.acc[1:n], rec.mag[1:n], np.full((n - 1, 1), rec.dt)])
    return np.ascontiguousarray(rows), rec.q[0], rec.h, rec


def ns_per_update(gen, rows, q0, h, repeats=TIMING_REPEATS):
    """Median ns per ``PREFIX_update`` of the library in ``gen`` (double, gcc -O2) and the
    mean solver steps (``timing.c`` with the library's C names; the start-up ramp off
    where the model has a ``start_time``)."""
    api = api_prefix(gen)
    with open(os.path.join(HERE, "timing.c")) as fh:
        source = c_prefixed(fh.read(), api)
    with open(os.path.join(gen, "include", f"{api}.h")) as fh:
        if " start_time;" not in fh.read():
            source = source.replace("    config.start_time = 0;\n", "")
    with tempfile.TemporaryDirectory() as tmp:
        lib, src = os.path.join(tmp, "libtiming.so"), os.path.join(tmp, "timing.c")
        with open(src, "w") as fh:
            fh.write(source)
        run_tool(["cc", "-std=c99", "-O2", "-shared", "-fPIC", "-I" + os.path.join(gen, "include"), src,
                  os.path.join(gen, "src", f"{api}.c"), kernels_source(gen, "double"), "-lm", "-o", lib])
        dll = ctypes.CDLL(lib)
        dp = ctypes.POINTER(ctypes.c_double)
        fn = getattr(dll, f"{api}_time_batch")
        fn.argtypes = [dp, ctypes.c_long, dp, dp, ctypes.c_int, dp, ctypes.POINTER(ctypes.c_long)]
        fn.restype = ctypes.c_int
        ns = np.zeros(repeats)
        its = ctypes.c_long(0)
        rows_c, q0_c, h_c = (np.ascontiguousarray(a, dtype=float) for a in (rows, q0, h))
        failures = fn(rows_c.ctypes.data_as(dp), len(rows), q0_c.ctypes.data_as(dp), h_c.ctypes.data_as(dp), repeats,
                      ns.ctypes.data_as(dp), ctypes.byref(its))
    if failures:
        raise RuntimeError(f"{failures} updates failed in the timing run")
    return float(np.median(ns)), its.value / len(rows)


def vqf_ns_per_sample(rows, repeats=TIMING_REPEATS):
    """Median ns per sample of VQF's compiled ``updateBatch`` on the same rows."""
    from vqf import VQF

    gyr, acc, mag = (np.ascontiguousarray(rows[:, i:i + 3]) for i in (0, 3, 6))
    times = []
    for _ in range(repeats):
        v = VQF(float(rows[0, 9]))
        t0 = time.perf_counter()
        v.updateBatch(gyr, acc, mag)
        times.append((time.perf_counter() - t0) * 1e9 / len(rows))
    return statistics.median(times)


def angle_to_ipopt(model, broad_dir=None, progress=None, samples=None):
    """``{run: worst attitude difference (deg)}`` of the model's C (double) against its
    IPOPT run on both scenarios (scenarios preset, ``epahrs compare``; their first
    ``samples`` updates, all when ``None``) and, with
    ``broad_dir``, of the built-in model's on the BROAD trials (default preset; against
    the built-in Python estimator with IPOPT)."""
    from ..data.readers import broad_trials, read_broad
    from . import bench, metrics
    from .compare import compare_model

    out = {}
    for name in ("paper-sim", "paper-exp"):
        out[name] = compare_model(model, name, samples=samples)["max_angle_diff_deg"]
        if progress:
            progress(name)
    if broad_dir:
        for path in broad_trials(broad_dir):
            log = read_broad(path)
            cfg = bench.config_for("epahrs", log)
            ref = bench.run_ours(log, cfg, "ipopt")[0]
            ours = bench.run_ours(log, cfg, "c")[0]
            out[log.name] = float(metrics.error_angles(ours[:, :4], ref[:, :4])[0].max())
            if progress:
                progress(log.name)
    return out


@contextlib.contextmanager
def fresh_generated_c(model):
    """The library ``epahrs generate`` writes today for ``model`` (for the built-in one,
    ``generated_c/``), in a temporary folder removed afterwards (the measurements build
    into it)."""
    from ..codegen.generate import generate

    with tempfile.TemporaryDirectory(prefix="epahrs_perf_") as tmp:
        gen = os.path.join(tmp, "generated_c")
        generate(model, gen)
        yield gen


def measure(model, broad_dir=None, progress=None, samples=None):
    """All figures of ``model``'s library (tools that are not installed give ``None``):
    instructions per tracking update (x86 double and float, M4F, M0; the first update
    and a new ``dt`` at every update), wall time beside VQF's, flash, RAM, and the
    distance to IPOPT (:func:`angle_to_ipopt`, over ``samples`` updates of each scenario)."""
    out = {key: None for key in ("x86_instructions_per_update", "x86_instructions_per_update_float",
                                 "m4f_instructions_per_update", "m0_instructions_per_update",
                                 "m4f_flash_bytes", "m4f_update_flash_bytes", "m4f_library_flash_bytes", "m0_flash_bytes",
                                 "ram_bytes")}
    out["model"] = model.name
    with fresh_generated_c(model) as gen:
        if shutil.which("valgrind"):
            out["x86_instructions_per_update"] = x86_instructions(gen, "double")
            out["x86_instructions_per_update_float"] = x86_instructions(gen, "float")
            out["x86_instructions_imu"] = x86_instructions(gen, "double", imu=True)
        rows, q0, h, _ = timing_rows()
        out["ns_per_update"], out["iterations_per_update"] = ns_per_update(gen, rows, q0, h)
        out["vqf_ns_per_sample"] = vqf_ns_per_sample(rows)
        out["timing_samples"] = len(rows)
        if shutil.which("arm-none-eabi-gcc"):
            for target in ("m4f", "m0"):
                out[f"{target}_flash_bytes"] = linked_flash(gen, target, "init_update")
            detail = ram(gen)
            out.update({"m4f_update_flash_bytes": linked_flash(gen, "m4f", "update"),
                        "m4f_update_imu_flash_bytes": linked_flash(gen, "m4f", "update_imu"),
                        "m4f_library_flash_bytes": library_flash(gen, "m4f"), "ram_detail": detail,
                        "ram_bytes": sum(detail.values())})
            if shutil.which("qemu-system-arm"):
                for target in ("m4f", "m0"):
                    out[f"{target}_instructions_per_update"], out[f"{target}_instructions_first_update"] = \
                        arm_instructions(gen, target, first=True)
                    out[f"{target}_instructions_new_dt"] = arm_instructions(gen, target, new_dt=True)
                    out[f"{target}_instructions_imu"] = arm_instructions(gen, target, imu=True)
    if progress:
        progress("instructions, time, sizes")
    out["angle_to_ipopt_deg"] = angle_to_ipopt(model, broad_dir, progress, samples)
    out["ipopt_samples"] = samples
    out["max_angle_diff_to_ipopt_deg"] = max(out["angle_to_ipopt_deg"].values())
    return out


def synthetic_log_csv(path, samples=1_000_000, rate=1000.0, seed=0):
    """A CSV log of ``samples`` at ``rate`` with ±5 % jitter and 1 % of the samples
    dropped, of a sensor still for 5 s (its gyro bias learnt there, as a real log's
    start gives it), then turning slowly (roll ``−0.6 cos 0.5t``, pitch ``0.67 sin 0.3t``,
    heading ``−cos 0.1t``, rad, ENU, faded in over 5 s): the gyro the mean rate over
    each interval plus a bias and noise, the accelerometer and magnetometer gravity and
    the field turned into the body frame, with noise. Returns the number of rows."""
    from scipy.spatial.transform import Rotation

    from ..outputs import atomic_open

    rng = np.random.default_rng(seed)
    t = np.cumsum(np.full(samples, 1 / rate) * (1 + rng.uniform(-0.05, 0.05, samples)))[rng.random(samples) >= 0.01]
    n = len(t)
    fade = np.clip((t - 5.0) / 5.0, 0.0, 1.0)[:, None]
    body_to_n = Rotation.from_euler("ZYX", fade * np.column_stack([-np.cos(0.1 * t), 0.67 * np.sin(0.3 * t),
                                                                   -0.6 * np.cos(0.5 * t)]))
    step = (body_to_n[:-1].inv() * body_to_n[1:]).as_rotvec() / np.diff(t)[:, None]  # q_k = q_k-1 ⊗ exp(½ω Δt)
    gyr = np.vstack([step[:1], step]) + [0.01, -0.005, 0.003] + 0.003 * rng.standard_normal((n, 3))
    to_body = body_to_n.inv()
    acc = to_body.apply([0.0, 0.0, 9.81]) + 0.05 * rng.standard_normal((n, 3))
    mag = to_body.apply([0.0, 20.0, -40.0]) + 0.2 * rng.standard_normal((n, 3))
    with atomic_open(path) as fh:
        fh.write("t,gyr_x,gyr_y,gyr_z,acc_x,acc_y,acc_z,mag_x,mag_y,mag_z\n")
        np.savetxt(fh, np.column_stack([t, gyr, acc, mag]), delimiter=",", fmt="%.6f")
    return n


def batch_figures(samples=1_000_000, progress=None):
    """What a long log costs: ``epahrs run`` and ``epahrs smooth`` on a CSV of ``samples``
    (1 kHz, jitter, gaps) as subprocesses (wall time, peak memory against the file's size), and the C
    engine's batch call on its samples (``CModel.run_log``, samples/s, best of three)."""
    import subprocess
    import sys

    from ..config import preset
    from ..data.readers import read_csv
    from .methods import make_ours

    out = {}
    with tempfile.TemporaryDirectory(prefix="epahrs_batch_") as tmp:
        path = os.path.join(tmp, "log.csv")
        out["samples"] = synthetic_log_csv(path, samples)
        out["file_mb"] = os.path.getsize(path) / 1e6
        if progress:
            progress("log written")
        for command in ("run", "smooth"):
            args = [command, "--input", path, "--output", os.path.join(tmp, f"{command}.csv")]
            # The command as a user runs it, reporting its own peak resident set at exit: VmHWM
            # (kB) of its address space, not getrusage's, which keeps the parent's from before exec.
            wrapper = ("import runpy, sys\n"
                       f"sys.argv = ['epahrs'] + {args!r}\n"
                       "try:\n    runpy.run_module('epahrs.cli', run_name='__main__')\n"
                       "finally:\n    hwm = [l.split()[1] for l in open('/proc/self/status') if l.startswith('VmHWM')]\n"
                       "    print('peak_kib', hwm[0], file=sys.stderr)\n")
            if command == "run":  # builds and caches the libraries first
                subprocess.run([sys.executable, "-m", "epahrs.cli", *args[:3], "--output",
                                os.path.join(tmp, "warm.csv")], capture_output=True, text=True, check=True)
            t0 = time.perf_counter()
            res = subprocess.run([sys.executable, "-c", wrapper], capture_output=True, text=True)
            out[f"{command}_seconds"] = time.perf_counter() - t0
            if res.returncode != 0:
                raise RuntimeError(f"epahrs {command} failed:\n{res.stderr[-2000:]}")
            out[f"{command}_peak_mb"] = int(res.stderr.rsplit("peak_kib", 1)[1].split()[0]) * 1024 / 1e6
            if progress:
                progress(f"epahrs {command}")
        out.update(live_figures(path))
        if progress:
            progress("epahrs run --input -")
        log = read_csv(path)
    est = make_ours(preset("default"))
    rates = []
    for _ in range(3):
        est.init(acc=log.acc[0], mag=log.mag[0])
        t0 = time.perf_counter()
        est.run_log(log.t, log.gyr, log.acc, log.mag)
        rates.append((len(log) - 1) / (time.perf_counter() - t0))
    out["run_log_samples_per_s"] = max(rates)
    return out


def _count(v, unit=""):
    return "n/a (tool missing)" if v is None else f"{v:,.0f}{unit}"


def format_figures(r, title):
    """What ``epahrs perf`` prints of :func:`measure`'s figures ``r``, under ``title``."""
    lines = [title,
             f"  x86-64 gcc -O2, double, instructions (callgrind)   {_count(r['x86_instructions_per_update'])}",
             f"  x86-64 gcc -O2, float, instructions (callgrind)    {_count(r['x86_instructions_per_update_float'])}",
             f"  x86-64 gcc -O2, double, wall time (median of runs) {r['ns_per_update']:.0f} ns"
             f"   (VQF updateBatch on the same samples: {r['vqf_ns_per_sample']:.0f} ns/sample)",
             f"  Gauss-Newton steps per update (mean)               {r['iterations_per_update']:.3f}",
             f"  Cortex-M4F -Os, float, instructions (QEMU trace)   {_count(r['m4f_instructions_per_update'])}",
             f"  Cortex-M0 -Os, float, instructions (QEMU trace)    {_count(r['m0_instructions_per_update'])}"]
    if r.get("m0_instructions_first_update") is not None:
        lines += [f"  the first update, or one with a new dt (its constants): M4F "
                  f"{_count(r['m4f_instructions_first_update'])}, M0 {_count(r['m0_instructions_first_update'])}",
                  f"  a new dt at every update (a jittery clock): M4F {_count(r['m4f_instructions_new_dt'])}, "
                  f"M0 {_count(r['m0_instructions_new_dt'])}",
                  f"  without a magnetometer reading (epahrs_update_imu, 6D): x86 double "
                  f"{_count(r.get('x86_instructions_imu'))}, M4F {_count(r['m4f_instructions_imu'])}, "
                  f"M0 {_count(r['m0_instructions_imu'])}"]
    lines.append(f"flash, float -Os, config_default + init_attitude + update linked: M4F "
                 f"{_count(r['m4f_flash_bytes'], ' B')}, M0 {_count(r['m0_flash_bytes'], ' B')}; update alone M4F "
                 f"{_count(r['m4f_update_flash_bytes'], ' B')}, update_imu alone M4F "
                 f"{_count(r.get('m4f_update_imu_flash_bytes'), ' B')}; whole library M4F "
                 f"{_count(r['m4f_library_flash_bytes'], ' B')}")
    if r.get("ram_detail"):
        d = r["ram_detail"]
        lines.append(f"RAM (float, M4F): state {d['state']} B + peak stack of the update {d['stack']} B = "
                     f"{r['ram_bytes']} B")
    lines.append("worst attitude difference, generated C (double) vs IPOPT run"
                 + (f" (first {r['ipopt_samples']} updates):" if r.get("ipopt_samples") else ":"))
    lines += [f"  {name:<40} {deg:.1e} deg" for name, deg in r["angle_to_ipopt_deg"].items()]
    return "\n".join(lines)


#: Rows of :func:`live_figures`: through the pipe at once, and one at a time.
LIVE_ROWS, LIVE_PROBES = 20_000, 300


def live_figures(path, rows=LIVE_ROWS, probes=LIVE_PROBES):
    """``epahrs run --input - --output -`` with the CSV ``path`` piped in, as a serial
    port would: its throughput (the first ``rows`` samples written at once, rows/s from
    its first estimate row to its last) and its latency (``probes`` samples written one
    at a time, each after the estimate of the one before has come: the median and the
    99th percentile from writing a row to reading its estimate)."""
    import subprocess
    import sys
    import threading

    with open(path) as fh:
        lines = list(itertools.islice(fh, rows + 1))
    cmd = [sys.executable, "-m", "epahrs.cli", "run", "--input", "-", "--output", "-"]
    proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    writer = threading.Thread(target=lambda: (proc.stdin.writelines(lines), proc.stdin.close()))
    writer.start()
    proc.stdout.readline()  # the header
    proc.stdout.readline()  # the start
    t0, n = time.perf_counter(), 0
    for _ in proc.stdout:
        n += 1
    seconds = time.perf_counter() - t0
    writer.join()
    proc.wait()
    proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    proc.stdin.write(lines[0])
    proc.stdin.flush()
    proc.stdout.readline()
    latency = []
    for line in lines[1:probes + 2]:
        t1 = time.perf_counter()
        proc.stdin.write(line)
        proc.stdin.flush()
        proc.stdout.readline()
        latency.append(time.perf_counter() - t1)
    proc.stdin.close()
    proc.wait()
    latency = np.array(latency[1:])  # the first is the start, with its library loading
    return {"live_rows": n, "live_rows_per_s": n / seconds, "live_latency_ms_median": 1e3 * float(np.median(latency)),
            "live_latency_ms_p99": 1e3 * float(np.percentile(latency, 99))}


def format_batch(r):
    """What ``epahrs perf --batch`` prints of :func:`batch_figures`' ``r``."""
    return "\n".join([
        f"a CSV log of {r['samples']:,} samples (1 kHz, ±5 % jitter, 1 % dropped), {r['file_mb']:.0f} MB:",
        f"  epahrs run (C engine, double): {r['run_seconds']:.2f} s wall, peak memory {r['run_peak_mb']:.0f} MB "
        f"({r['run_peak_mb'] / r['file_mb']:.1f}x the file)",
        f"  epahrs smooth (the whole log as one problem, C engine): {r['smooth_seconds']:.2f} s wall, peak memory "
        f"{r['smooth_peak_mb']:.0f} MB",
        f"  CModel.run_log (the rule of epahrs run, in C): {r['run_log_samples_per_s']:,.0f} samples/s",
        f"  epahrs run --input - --output - (a live stream through a pipe): {r['live_rows_per_s']:,.0f} rows/s "
        f"({r['live_rows']:,} rows written at once); a row written to its estimate read: median "
        f"{r['live_latency_ms_median']:.2f} ms, 99th percentile {r['live_latency_ms_p99']:.2f} ms"])


def format_profile(r, target, name="epahrs"):
    """What ``epahrs perf --profile`` prints of :func:`arm_profile`'s ``r`` for the
    library whose C names start with ``name``."""
    total = sum(r["functions"].values())
    lines = [f"one {name}_update on {target} (float, -Os, QEMU trace, tracking): {total:,.0f} instructions",
             "by function of the library, with the routines it calls:"]
    lines += [f"  {fn:<32} {n:9,.0f}  {100 * n / total:5.1f} %" for fn, n in r["owners"].items()]
    lines.append("library routines: calls per update, instructions per call:")
    lines += [f"  {fn:<32} {r['calls'][fn]:7,.1f}  {n / r['calls'][fn]:7.1f}" for fn, n in r["functions"].items()
              if fn in r["calls"] and library_routine(fn)]
    if r["operations"]:
        symbols = dict(zip(SOFT_FLOAT_ARITHMETIC, "×+−÷√"))
        lines.append("floating-point library calls per update (soft float, sqrtf), by function of the library:")
        for fn, ops in r["operations"].items():
            detail = ", ".join(f"{ops[k]:,.0f} {sym}" for k, sym in symbols.items() if k in ops)
            lines.append(f"  {fn:<32} {sum(ops.values()):7,.0f}  ({detail})")
    return "\n".join(lines)
