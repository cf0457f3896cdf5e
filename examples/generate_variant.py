"""2. Generate C for the variant of `prototype_variant.py`.

Its embedded solver (Newton-KKT steps on the robust objective under qᵀq = 1, a pure
CasADi Function of (x̂, y, p)) exported with CasADi's CodeGenerator, then compiled
with the system compiler into a shared library.

    python examples/generate_variant.py [OUT_DIR]
"""

import os
import subprocess
import sys

import casadi as ca

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from prototype_variant import robust_objective  # noqa: E402

from epahrs.symbolic import problem  # noqa: E402

ITERATIONS = 6


def variant_solver():
    return problem.kkt_solver(robust_objective, ITERATIONS, name="robust_newton")


def main(out_dir="variant_c"):
    os.makedirs(out_dir, exist_ok=True)
    cg = ca.CodeGenerator("robust_newton.c", {"with_header": True})
    cg.add(variant_solver())
    cg.generate(out_dir + os.sep)
    src, lib = os.path.join(out_dir, "robust_newton.c"), os.path.join(out_dir, "robust_newton.so")
    subprocess.run(["cc", "-O2", "-fPIC", "-shared", src, "-lm", "-o", lib], check=True)
    print(f"generated {src} ({os.path.getsize(src)} bytes) and built {lib}")
    return lib


if __name__ == "__main__":
    main(*sys.argv[1:])
