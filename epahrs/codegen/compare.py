"""``epahrs compare``: the generated C against the IPOPT-reference estimator."""

from __future__ import annotations

import numpy as np

from ..evaluation import metrics, scenarios
from ..evaluation.methods import run_c, run_epahrs

#: Tolerances of the comparison: the worst attitude difference to the IPOPT run, in
#: degrees (the embedded solver stops within ``solve_tol`` of each optimum).
TOLERANCE_DEG = {"double": 0.01, "float": 0.05}


def reference_run(scn, config="scenarios", solver="ipopt", progress=None):
    """The Python estimator started like ``epahrs_init_attitude``: ``(q, a, bias)``."""
    est = run_epahrs(scn, config, solver, progress=progress)
    return est.q, est.a, est.bias


def c_run(scn, config="scenarios", real="double", lib=None):
    """The generated C on a scenario (``methods.run_c``): ``(q, a, bias)``."""
    est = run_c(scn, config, real, lib)
    return est.q, est.a, est.bias


def differences(ref, other):
    """Max and RMS differences of q, a and bias, and the worst attitude angle."""
    out = {}
    for name, r, o in zip(("quat", "accel", "bias"), ref, other):
        d = np.abs(np.asarray(o) - np.asarray(r))
        out[f"max_{name}_diff"] = float(d.max())
        out[f"rms_{name}_diff"] = float(np.sqrt(np.mean(d**2)))
    out["max_angle_diff_deg"] = float(metrics.error_angles(other[0], ref[0])[0].max())
    return out


def compare(scenario="paper-sim", real="double", config="scenarios", reference=None, lib=None):
    """Run the C, the IPOPT reference and the Python run of the C's solver; return the
    figures (``ok`` is false beyond :data:`TOLERANCE_DEG`): the differences to IPOPT,
    and ``max_quat_diff_vs_python``, the C's largest quaternion difference to the Python
    embedded solver's run."""
    scn = scenarios.scenario(scenario)
    ref = reference if reference is not None else reference_run(scn, config)
    result = {"scenario": scenario, "real": real, "config": config if isinstance(config, str) else "custom",
              "samples": len(scn.recording.t), "reference": "ipopt"}
    c = c_run(scn, config, real, lib=lib)
    result.update(differences(ref, c))
    python = reference_run(scn, config, solver="embedded")
    result["max_quat_diff_vs_python"] = float(np.abs(np.asarray(c[0]) - python[0]).max())
    result["tolerance_deg"] = TOLERANCE_DEG[real]
    result["ok"] = result["max_angle_diff_deg"] <= TOLERANCE_DEG[real]
    return result
