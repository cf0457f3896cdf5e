"""``epahrs perf``: executed instructions per ``epahrs_update`` and code size.

- x86-64: ``valgrind --tool=callgrind --toggle-collect=epahrs_update`` on the host
  build of ``examples/cortex-m/bench.c`` (gcc -O2, double and float).
- Cortex-M4F and M0 (float build, ``-Os``): the same benchmark under
  ``qemu-system-arm`` with one instruction per translation block and an execution
  trace; the instructions between the two calls of ``epahrs_bench_mark`` are counted.
- Flash and RAM: ``arm-none-eabi-size`` of the estimator's objects, the state struct
  and the kernel work array.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import tempfile

from .generate import generate

M4F = ["-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard"]
M0 = ["-mcpu=cortex-m0", "-mthumb"]
UPDATES = {"m4f": 10, "m0": 1}
MACHINES = {"m4f": "mps2-an386", "m0": "microbit"}


def _run(cmd, **kw):
    res = subprocess.run(cmd, capture_output=True, text=True, **kw)
    if res.returncode != 0:
        raise RuntimeError(f"{' '.join(map(str, cmd))} failed:\n{res.stdout}\n{res.stderr}")
    return res


def x86_instructions(gen, real, updates=10):
    ex = os.path.join(gen, "examples", "cortex-m")
    exe = os.path.join(ex, "build", f"bench_host_{real}")
    os.makedirs(os.path.dirname(exe), exist_ok=True)
    flags = ["-DEPAHRS_FLOAT"] if real == "float" else []
    _run(["cc", "-std=c99", "-O2", *flags, f"-DBENCH_UPDATES={updates}", "-I" + os.path.join(gen, "include"),
          "-I" + os.path.join(gen, "src"), "-I" + ex, os.path.join(ex, "bench.c"),
          os.path.join(gen, "src", "epahrs.c"), os.path.join(gen, "src", f"epahrs_kernels_{real}.c"), "-lm", "-o", exe])
    out = exe + ".callgrind"
    _run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", "--toggle-collect=epahrs_update", exe])
    with open(out) as fh:
        total = int(re.search(r"^(?:summary|totals): (\d+)", fh.read(), re.M).group(1))
    return total / updates


def arm_instructions(gen, target):
    ex = os.path.join(gen, "examples", "cortex-m")
    n = UPDATES[target]
    elf = os.path.join(ex, "build", f"bench_{target}.elf")
    _run(["make", "-s", f"build/bench_{target}.elf", f"ARMFLAGS=-Os -ffunction-sections -fdata-sections "
          f"-DEPAHRS_FLOAT -DBENCH_UPDATES={n}"], cwd=ex)
    mark = _run(["arm-none-eabi-nm", elf]).stdout
    addr = int(re.search(r"^([0-9a-f]+) T epahrs_bench_mark$", mark, re.M).group(1), 16) & ~1
    with tempfile.TemporaryDirectory() as tmp:
        trace = os.path.join(tmp, "trace.log")
        _run(["qemu-system-arm", "-M", MACHINES[target], "-nographic", "-semihosting", "-singlestep",
              "-d", "exec,nochain", "-D", trace, "-kernel", elf], timeout=600)
        lines = _run(["grep", "-n", "-m2", f"/{addr:08x}/", trace]).stdout.splitlines()
    first, second = (int(line.split(":")[0]) for line in lines[:2])
    return (second - first - 1) / n


def arm_sizes(gen, target):
    flags = {"m4f": M4F, "m0": M0}[target]
    total = {"text": 0, "data": 0, "bss": 0}
    with tempfile.TemporaryDirectory() as tmp:
        for src in ("src/epahrs.c", "src/epahrs_kernels_float.c"):
            obj = os.path.join(tmp, os.path.basename(src) + ".o")
            _run(["arm-none-eabi-gcc", *flags, "-Os", "-ffunction-sections", "-DEPAHRS_FLOAT",
                  "-I" + os.path.join(gen, "include"), "-c", os.path.join(gen, src), "-o", obj])
            text, data, bss = _run(["arm-none-eabi-size", obj]).stdout.splitlines()[1].split()[:3]
            total["text"] += int(text)
            total["data"] += int(data)
            total["bss"] += int(bss)
    return total


def ram_bytes(gen):
    """Float build: the state struct and the update's work array (both in bytes)."""
    with open(os.path.join(gen, "include", "epahrs.h")) as fh:
        state_size = int(re.search(r"#define EPAHRS_STATE_SIZE (\d+)", fh.read()).group(1))
    with open(os.path.join(gen, "src", "epahrs.c")) as fh:
        work = int(re.search(r"#define UPDATE_W \((\d+) \+ 1\)", fh.read()).group(1)) + 1
    return {"state": 4 * (state_size + 3 + 7) + 4, "update_work_array": 4 * work}


def measure(gen=None):
    """All figures; tools that are not installed give ``None``."""
    tmp = None
    if gen is None:
        tmp = tempfile.mkdtemp(prefix="epahrs_perf_")
        gen = os.path.join(tmp, "generated_c")
        generate(gen)
    out = {"x86_instructions_per_update": None, "x86_instructions_per_update_float": None,
           "m4f_instructions_per_update": None, "m0_instructions_per_update": None}
    if shutil.which("valgrind"):
        out["x86_instructions_per_update"] = x86_instructions(gen, "double")
        out["x86_instructions_per_update_float"] = x86_instructions(gen, "float")
    if shutil.which("arm-none-eabi-gcc"):
        for target in ("m4f", "m0"):
            out[f"{target}_flash_bytes"] = arm_sizes(gen, target)["text"]
            if shutil.which("qemu-system-arm"):
                out[f"{target}_instructions_per_update"] = arm_instructions(gen, target)
    out["ram_bytes"] = ram_bytes(gen)
    if tmp:
        shutil.rmtree(tmp, ignore_errors=True)
    return out
