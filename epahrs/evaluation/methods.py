"""Running each method (the project's estimator, MEKF, AEKF) on a scenario."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..config import preset
from ..engines.builtin import Estimator
from ..models.default import model as builtin
from ..models.default import model_of, params_of
from ..symbolic.baselines import aekf_function, mekf_function
from ..symbolic.numeric import Numeric
from ..codegen.build import build, default_source_dir
from ..engines.runs import make_estimator


@dataclasses.dataclass
class Estimates:
    """A method's output on a recording: one row per sample (row 0 = the start)."""

    q: np.ndarray
    bias: np.ndarray
    a: np.ndarray | None = None
    xhat: np.ndarray | None = None
    ipopt_failures: int = 0
    max_embedded_diff: float | None = None  #: per-sample |Newton − IPOPT|, same problem


def scenario_config(config, rec):
    """A preset name as the preset in the recording's frame; a ``Config`` as it is."""
    return preset(config, frame=rec.frame) if isinstance(config, str) else config


def run_epahrs(scn, config="scenarios", solver="ipopt", progress=None, **kwargs):
    """The estimation-prediction AHRS on a scenario, started at ``scn.q0_est`` with
    the true field (the start of the C API's ``epahrs_init_attitude``); a preset name
    is taken in the scenario's frame."""
    rec = scn.recording
    est = Estimator(scenario_config(config, rec), solver=solver, **kwargs)
    est.init(q=scn.q0_est, h=rec.h)
    x0, b0 = est.estimate, est.bias
    res = est.run(rec.gyr[1:], rec.acc[1:], rec.mag[1:], rec.dt, progress=progress)
    return Estimates(
        q=np.vstack([x0[0:4], res["q"]]),
        bias=np.vstack([b0, res["bias"]]),
        a=np.vstack([x0[4:7], res["acceleration"]]),
        xhat=np.vstack([x0, res.prediction]),
        ipopt_failures=est.ipopt_failures,
        max_embedded_diff=est.max_embedded_diff if est.check_embedded else None,
    )


def make_ours(config, engine="c", real="double", lib=None):
    """The built-in model (``epahrs/models/default.py``) with the parameters of
    ``config`` (a :class:`~epahrs.config.Config`) as ``engines.runs.make_estimator``
    makes it (the ``paper`` preset: its ``paper_model``); the C engine is the library of
    ``generated_c/`` (compiled unless ``lib`` is a library built from it), the paper
    model's generated into the cache."""
    model = model_of(config)
    if model is not builtin:  # the paper's model: its own library, from the cache
        lib = None
    elif engine == "c" and lib is None:
        lib = build(builtin, real, default_source_dir())
    return make_estimator(model, engine, real, params_of(config), lib)


def run_c(scn, config="scenarios", real="double", lib=None):
    """The generated C (built with the system compiler) on a scenario, started like
    :func:`run_epahrs`."""
    rec = scn.recording
    est = make_ours(scenario_config(config, rec), "c", real, lib).init(q=scn.q0_est, h=rec.h)
    x, b = [est.estimate], [est.signal("bias")]
    for k in range(1, len(rec.t)):  # at the scenario's dt (a time column's differences are not)
        x.append(est.update(rec.gyr[k], rec.acc[k], rec.mag[k], rec.dt))
        b.append(est.signal("bias"))
    x = np.array(x)
    return Estimates(q=x[:, 0:4], bias=np.array(b), a=x[:, 4:7])


def ekf_noise(rec):
    """The EKFs' noise vector from the simulator's settings (same as the truth)."""
    nz = rec.noise
    return np.array([nz.gyr, nz.acc, nz.mag, nz.bias_drive * math.sqrt(rec.dt), 1.0 / nz.bias_tau])


def ekf_run(kind, q0, P0, gyr, acc, mag, dts, g, h, noise):
    """MEKF (``kind="mekf"``) or AEKF (``"aekf"``) from ``(q0, zero bias, P0)``, one
    update per row after the first; returns ``(q (N, 4), bias (N, 3))``."""
    f = Numeric({"mekf": mekf_function, "aekf": aekf_function}[kind]())
    q, b, P = q0, np.zeros(3), P0
    n = len(gyr)
    qs, bs = np.empty((n, 4)), np.empty((n, 3))
    qs[0], bs[0] = q, b
    for k in range(1, n):
        q, b, P = f(q, b, P, gyr[k], acc[k], mag[k], dts[k - 1], g, h, noise).values()
        qs[k], bs[k] = q, b
    return qs, bs


def ekf_covariance(kind, sigma_att, sigma_bias):
    """Initial covariance: attitude error (MEKF) or quaternion components (AEKF, half
    the angle), and bias."""
    if kind == "mekf":
        return np.diag([sigma_att**2] * 3 + [sigma_bias**2] * 3)
    return np.diag([(sigma_att / 2) ** 2] * 4 + [sigma_bias**2] * 3)


def run_ekf(scn, kind, sigma_att0=math.pi / 2, sigma_bias0=0.05):
    """MEKF or AEKF on a scenario, started at ``scn.q0_est``."""
    rec = scn.recording
    qs, bs = ekf_run(kind, scn.q0_est.copy(), ekf_covariance(kind, sigma_att0, sigma_bias0), rec.gyr, rec.acc,
                     rec.mag, np.full(len(rec.t) - 1, rec.dt), rec.g, rec.h, ekf_noise(rec))
    return Estimates(q=qs, bias=bs)
