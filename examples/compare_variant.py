"""3. Compare the variant's generated C with its IPOPT reference.

Loads the library of `generate_variant.py` back as a CasADi Function
(`casadi.external`) and solves the same problems as `prototype_variant.py` with it
and with IPOPT. Exits non-zero if they differ by more than 1e-8.

    python examples/compare_variant.py [OUT_DIR]
"""

import os
import sys

import casadi as ca
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import generate_variant  # noqa: E402
from prototype_variant import robust_objective, samples  # noqa: E402

from epahrs.symbolic import problem  # noqa: E402


def main(out_dir="variant_c"):
    lib = os.path.join(out_dir, "robust_newton.so")
    if not os.path.exists(lib):
        generate_variant.main(out_dir)
    c_solver = ca.external("robust_newton", lib)
    ipopt = problem.ipopt_solver(robust_objective)
    worst = 0.0
    for _, xhat, y, p in samples():
        x_ref = np.array(ipopt(x0=xhat, p=ca.vertcat(xhat, y, p), lbg=0, ubg=0)["x"]).ravel()
        x_c = np.array(c_solver(xhat, y, p)).ravel()
        worst = max(worst, float(np.abs(x_c - x_ref).max()))
    print(f"generated C of the variant vs IPOPT: max |x_C - x_ipopt| = {worst:.2e} over {len(samples())} problems")
    return 0 if worst <= 1e-8 else 1


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:]))
