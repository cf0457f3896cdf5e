"""``epahrs fuzz`` and ``epahrs longrun``: the generated C under arbitrary input and over
a long mission. Both build a harness of ``generated_c/harness`` against the
library sources and parse the line it prints.

- ``fuzz``: ``epahrs_fuzz.c`` with AddressSanitizer and UBSan (no recovery: any error
  aborts), driven by its seeded random main; or with ``libfuzzer_seconds`` by
  libFuzzer (clang), coverage-guided, for that long.
- ``longrun``: ``epahrs_longrun.c`` at -O2 (synthetic 285.7 Hz stream, rests and
  motion), any number of updates.
"""

from __future__ import annotations

import os
import re
import shutil
import tempfile

from ..codegen.text import api_prefix
from ..codegen.build import default_source_dir
from ..codegen.build import compiler, run_tool

SANITIZE = ["-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-g", "-O1"]
WARN = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic"]


def compile_library(gen, harness, real, flags, out, cc=None):
    """Build ``harness`` (``fuzz`` or ``longrun``) of the library in ``gen`` (the
    built-in's or a model's: its C names' prefix read from its header); ``flags`` may
    name ``-DEPAHRS_...`` macros, given the library's prefix."""
    gen = gen or default_source_dir()
    cc = cc or compiler()
    name = api_prefix(gen)
    srcs = [os.path.join(gen, "harness", f"{name}_{harness}.c"), os.path.join(gen, "src", f"{name}.c"),
            os.path.join(gen, "src", f"{name}_kernels_{real}.c")]
    flags = [f.replace("-DEPAHRS_", f"-D{name.upper()}_") for f in flags]
    real_flag = [f"-D{name.upper()}_FLOAT"] if real == "float" else []
    run_tool([cc, *WARN, *flags, *real_flag, "-I" + os.path.join(gen, "include"), "-I" + os.path.join(gen, "src"),
              *srcs, "-lm", "-o", out])


def _parse(line):
    """``key value key value ...`` → dict of numbers."""
    words = line.split()
    return {k: float(v) for k, v in zip(words[0::2], words[1::2])}


def fuzz(executions=100_000, seed=1, real="double", gen=None, timeout=3600):
    """The seeded fuzz run under ASan/UBSan; ``{executions, accepted, rejected,
    worst_norm_error}`` (a violation raises ``RuntimeError`` with the report)."""
    if executions < 1:
        raise ValueError(f"executions must be >= 1, got {executions}")
    with tempfile.TemporaryDirectory() as tmp:
        exe = os.path.join(tmp, "epahrs_fuzz")
        compile_library(gen, "fuzz", real, SANITIZE + ["-DEPAHRS_FUZZ_MAIN"], exe)
        out = run_tool([exe, executions, seed], timeout=timeout).stdout
    return {**_parse(out.strip().splitlines()[-1]), "real": real, "seed": seed, "driver": "seeded"}


def libfuzzer(seconds=600, real="double", gen=None, corpus=None):
    """libFuzzer (clang) with ASan/UBSan for ``seconds``; ``{executions, coverage,
    seconds}`` from its final statistics."""
    if not shutil.which("clang"):
        raise RuntimeError("libFuzzer needs clang")
    with tempfile.TemporaryDirectory() as tmp:
        exe = os.path.join(tmp, "epahrs_fuzz")
        compile_library(gen, "fuzz", real, SANITIZE + ["-fsanitize=fuzzer"], exe, cc="clang")
        corpus = corpus or os.path.join(tmp, "corpus")
        os.makedirs(corpus, exist_ok=True)
        res = run_tool([exe, f"-max_total_time={int(seconds)}", "-print_final_stats=1", corpus], timeout=seconds + 600)
    text = res.stdout + res.stderr
    execs = int(re.search(r"stat::number_of_executed_units:\s*(\d+)", text).group(1))
    cov = re.findall(r"cov: (\d+)", text)
    return {"executions": execs, "coverage": int(cov[-1]) if cov else None, "seconds": seconds, "real": real,
            "driver": "libfuzzer"}


def longrun(updates=10_000_000, real="float", seed=0, gen=None, timeout=7200):
    """``epahrs_longrun`` figures: ``{updates, hours, rejected, nonfinite,
    max_norm_deviation, max_abs_bias, final_bias_error, max_error_deg, rms_error_deg}``."""
    if updates < 1:
        raise ValueError(f"updates must be >= 1, got {updates}")
    with tempfile.TemporaryDirectory() as tmp:
        exe = os.path.join(tmp, "epahrs_longrun")
        compile_library(gen, "longrun", real, ["-O2"], exe)
        out = run_tool([exe, updates, seed], timeout=timeout).stdout
    return {**_parse(out.strip().splitlines()[-1]), "real": real, "seed": seed}


def format_fuzz(r):
    """What ``epahrs fuzz`` prints of :func:`fuzz`'s or :func:`libfuzzer`'s ``r``."""
    if r["driver"] == "libfuzzer":
        return (f"libFuzzer ({r['real']}, ASan+UBSan): {r['executions']:,} executions in {r['seconds']} s, "
                f"coverage {r['coverage']}, no violation")
    return (f"seeded fuzz ({r['real']}, ASan+UBSan, seed {r['seed']}): {r['executions']:,.0f} executions, "
            f"{r['accepted']:,.0f} calls accepted, {r['rejected']:,.0f} rejected with the state unchanged; "
            f"worst | |q| - 1 | {r['worst_norm_error']:.1e}; no violation")


def format_longrun(r):
    """What ``epahrs longrun`` prints of :func:`longrun`'s ``r`` (the bias figures for a
    model with a bias block or signal)."""
    bias = (f"max |bias| {r['max_abs_bias']:.4f} rad/s (true 0.02), final bias error {r['final_bias_error']:.4f} "
            "rad/s, " if "max_abs_bias" in r else "")
    return (f"{r['updates']:,.0f} updates ({r['hours']:.2f} h at 285.7 Hz, {r['real']}): rejected {r['rejected']:.0f}, "
            f"non-finite {r['nonfinite']:.0f}, max | |q| - 1 | {r['max_norm_deviation']:.2e}, {bias}"
            f"attitude error max {r['max_error_deg']:.2f} deg, RMS {r['rms_error_deg']:.2f} deg")
