"""Instruction, flash and RAM budgets of one ``epahrs_update`` of ``generated_c/`` (the
built-in model file's library). Instruction counts are repeatable (callgrind; a QEMU
trace), so a budget can be a test; wall time is not, so it is only printed by ``epahrs
perf``. Each budget is the limit the built-in library had before it was written from
the model file (DESIGN §12: its cost must not move): a change that makes the update
dearer must say so here."""

import os
import shutil

import pytest

from epahrs.codegen import perf

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
GEN = os.path.join(ROOT, "generated_c")

#: Measured by `epahrs perf` (docs/performance.md) with the acceleration estimated apart
#: from the tilt (issue "Acceleration": the paper's joint estimate is a model of its
#: own, so the default update no longer carries the acceleration in its tilt step);
#: with the magnetometer optional per sample (issue "Sensors as they come") it measured
#: 2,145 / 2,125 / 65,744, 8,176 B of update flash and 1,016 B of RAM, the model file's
#: library before that 2,097 / 2,075 / 65,334, 8,026 B and 992 B, the built-in's own
#: library 2,155 / 2,031 / 64,498, 7,676 B and 1,016 B.
MEASURED = {"x86_double": 1990, "m4f": 1989, "m0": 58706, "flash": 7490, "ram": 1008}
#: The limits: issue "One path"'s for x86, M0 and RAM; M4F within the Sensors issue's
#: 2,600 (with online calibration to come) at One path's 2,200; the update's flash
#: within the project's 8 KB.
LIMIT = {"x86_double": 2200, "m4f": 2200, "m0": 66000, "flash": 8 * 1024, "ram": 1024}


@pytest.fixture(scope="module")
def gen(tmp_path_factory):
    """A copy of generated_c/ (the benchmark builds into it)."""
    out = tmp_path_factory.mktemp("perf") / "generated_c"
    shutil.copytree(GEN, out, ignore=shutil.ignore_patterns("build"))
    return str(out)


@pytest.mark.skipif(not shutil.which("valgrind"), reason="needs valgrind")
def test_x86_instructions_within_budget(gen):
    count = perf.x86_instructions(gen, "double")
    print(f"x86-64 double: {count:,.0f} instructions per update (measured {MEASURED['x86_double']:,})")
    assert count <= LIMIT["x86_double"]


@pytest.mark.skipif(not (shutil.which("arm-none-eabi-gcc") and shutil.which("qemu-system-arm")),
                    reason="needs arm-none-eabi-gcc and qemu-system-arm")
@pytest.mark.parametrize("target", ["m4f", "m0"])
def test_cortex_m_instructions_within_budget(gen, target):
    count = perf.arm_instructions(gen, target)
    print(f"{target}: {count:,.0f} instructions per update (measured {MEASURED[target]:,})")
    assert count <= LIMIT[target]


@pytest.mark.skipif(not (shutil.which("arm-none-eabi-gcc") and shutil.which("qemu-system-arm")),
                    reason="needs arm-none-eabi-gcc and qemu-system-arm")
def test_m4f_update_with_a_new_dt_every_sample_within_budget(gen):
    """A jittery clock (a new dt at every update, so the per-sample weights and decays
    are computed every time) stays within the M4F goal of 2,600 instructions."""
    count = perf.arm_instructions(gen, "m4f", new_dt=True)
    print(f"m4f, a new dt every update: {count:,.0f} instructions")
    assert count <= 2600


@pytest.mark.skipif(not shutil.which("arm-none-eabi-gcc"), reason="needs arm-none-eabi-gcc")
def test_update_memory_within_budget(gen):
    """The limits on Cortex-M4F (float): state + peak stack of the update ≤ 1 KB,
    the update's code and constants ≤ 8 KB (measured: :data:`MEASURED`)."""
    perf._bench_elf(gen, "m4f")
    ram = perf.ram(gen)
    flash = perf.linked_flash(gen, "m4f", "update")
    print(f"M4F float: state {ram['state']} B + stack {ram['stack']} B; update code {flash} B")
    assert ram["state"] + ram["stack"] <= LIMIT["ram"]
    assert flash <= LIMIT["flash"]


@pytest.mark.skipif(not (shutil.which("arm-none-eabi-gcc") and shutil.which("qemu-system-arm")),
                    reason="needs arm-none-eabi-gcc and qemu-system-arm")
def test_m0_profile_accounts_for_every_instruction(gen):
    """`epahrs perf --profile m0` charges every traced instruction to a function (the
    same total as the count between the marks) and the update's kernels carry most; it
    charges every soft-float arithmetic call to the function that made it."""
    prof = perf.arm_profile(gen, "m0")
    count = perf.arm_instructions(gen, "m0")
    assert sum(prof["functions"].values()) == pytest.approx(count)
    assert sum(prof["owners"].values()) == pytest.approx(count)
    kernels = sum(v for k, v in prof["owners"].items() if k.startswith("epahrs_kernel_"))
    print(f"m0: {count:,.0f} instructions, {kernels / count:.0%} in the kernels")
    assert kernels > 0.8 * count
    assert prof["calls"]["__aeabi_fmul"] > 100  # soft float: the multiplications are calls
    # Each arithmetic call made by the library is charged to exactly one of its functions.
    for routine in ("__aeabi_fmul", "__aeabi_fadd", "__aeabi_fsub", "__aeabi_fdiv"):
        charged = sum(ops.get(routine, 0) for ops in prof["operations"].values())
        assert charged == pytest.approx(prof["calls"][routine])
    assert next(iter(prof["operations"])) == "epahrs_kernel_measure"  # the measurement makes the most
