"""Simulation and checks of the driver-torque estimator (eqs. 22-23, docs/torque.md)."""

from __future__ import annotations

import math

import control as ct
import numpy as np

from ..symbolic.torque import ColumnModel, design, step_function

DURATION_S = 6.0


def driver_torque(t):
    """Driver torque profile (N m): +2 step at 0.5 s, down to −1 at 2 s, back to 0 at
    3.5 s, then a 1.5 N m, 1 Hz sinusoid from 4 s."""
    d = np.where(t >= 0.5, 2.0, 0.0) + np.where(t >= 2.0, -3.0, 0.0) + np.where(t >= 3.5, 1.0, 0.0)
    return d + np.where(t >= 4.0, 1.5 * np.sin(2 * math.pi * (t - 4.0)), 0.0)


def motor_torque(t):
    """Assist-motor torque (N m at the motor): an open-loop profile, 0.1 N m at 1 s
    and a 0.05 N m, 3 Hz sinusoid."""
    return np.where(t >= 1.0, 0.1, 0.0) + 0.05 * np.sin(2 * math.pi * 3.0 * t)


def simulate(model=ColumnModel(), duration=DURATION_S):
    """``(t, Γ_d, Γ_Mot, Γ_LZ)``: the column torque through the sampled plant."""
    t = np.arange(int(round(duration / model.ts)) + 1) * model.ts
    gd, gm = driver_torque(t), motor_torque(t)
    glz = ct.forced_response(model.discrete(), T=t, U=np.vstack([gd, gm])).outputs
    return t, gd, gm, np.asarray(glz).ravel()


def run_symbolic(est, glz, gm):
    """The CasADi step Function over the whole record (``mapaccum``)."""
    f = step_function(est).mapaccum("torque_run", len(glz))
    _, y = f(np.zeros(est.order), glz.reshape(1, -1), gm.reshape(1, -1))
    return np.array(y).ravel()


def run_control(model, est, glz, gm):
    """The python-control reference, eq. 23 as written: ``v = Γ_LZ − H Γ_Mot``, then
    ``Γ̂ = (G⁻¹ · G_c) v`` with ``G⁻¹ G_c = tf(den_G, num_G) · G_c`` (proper), each
    stage simulated with ``forced_response``."""
    G, H = model.transfer_functions()
    Gc = ct.tf([1 - est.p], [1, -est.p], model.ts) ** est.m
    inv_g_gc = ct.tf(G.den[0][0], G.num[0][0], model.ts) * Gc
    t = np.arange(len(glz)) * model.ts
    v = glz - np.asarray(ct.forced_response(H, T=t, U=gm).outputs).ravel()
    y = ct.forced_response(inv_g_gc, T=t, U=v).outputs
    return np.asarray(y).ravel(), inv_g_gc


def step_figures(t, gd, y, ts):
    """Steady-state error at the end of the first step plateau, and the measured delay
    to 50 % of the first step."""
    plateau = (t > 1.8) & (t < 2.0)
    sse = float(np.abs(y[plateau] - gd[plateau]).max())
    k0 = int(np.argmax(t >= 0.5))
    k50 = k0 + int(np.argmax(y[k0:] >= 1.0))
    return sse, (k50 - k0) * ts


def evaluate(m=None, p=0.7, model=ColumnModel(), c_runs=None):
    """Everything ``epahrs torque`` reports (``c_runs``: optional callables
    ``real → Γ̂`` for the generated C)."""
    G, H = model.transfer_functions()
    est = design(G, H, m=m, p=p)
    t, gd, gm, glz = simulate(model)
    y_sym = run_symbolic(est, glz, gm)
    y_ctl, _ = run_control(model, est, glz, gm)
    sse, delay = step_figures(t, gd, y_sym, model.ts)
    out = {
        "order": est.order, "relative_degree": est.relative_degree, "m": est.m, "p": est.p, "ts": model.ts,
        "samples": len(t),
        "max_diff_symbolic_vs_control": float(np.abs(y_sym - y_ctl).max()),
        "steady_state_error": sse,
        "lag_s": est.lag_s(),
        "step_delay_50pct_s": delay,
        "rms_reconstruction_error": float(np.sqrt(np.mean((y_sym - gd) ** 2))),
        "max_reconstruction_error": float(np.abs(y_sym - gd).max()),
    }
    series = {"t": t, "driver": gd, "motor": gm, "column": glz, "symbolic": y_sym, "control": y_ctl}
    if c_runs:
        y_d, y_f = c_runs["double"](glz, gm), c_runs["float"](glz, gm)
        out["max_diff_generated_vs_symbolic"] = float(np.abs(y_d - y_sym).max())
        out["max_rel_diff_generated_float"] = float(np.abs(y_f - y_d).max() / np.abs(y_d).max())
        series["c_double"], series["c_float"] = y_d, y_f
    return out, series


def format_figures(figures, c_ran):
    """What ``epahrs torque`` prints of :func:`evaluate`'s ``figures`` (``c_ran``: the
    generated C was run beside them)."""
    lines = [f"driver-torque estimator (eq. 23): G of relative degree {figures['relative_degree']}, "
             f"G_c = ((1-p)/(z-p))^m with m = {figures['m']}, p = {figures['p']:g}; Ts = {figures['ts'] * 1e3:g} ms, "
             f"{figures['samples']} samples",
             f"  reconstruction error: rms {figures['rms_reconstruction_error']:.4f} N m, "
             f"max {figures['max_reconstruction_error']:.4f} N m (at the steps, the lag of G_c)",
             f"  steady-state error after a step: {figures['steady_state_error']:.2e} N m",
             f"  lag of G_c: {figures['lag_s'] * 1e3:.2f} ms (DC group delay m Ts/(1-p)); "
             f"step reaches 50 % after {figures['step_delay_50pct_s'] * 1e3:.1f} ms",
             f"  max |symbolic - python-control|: {figures['max_diff_symbolic_vs_control']:.2e} N m"]
    if c_ran:
        lines += [f"  max |generated C (double) - symbolic|: {figures['max_diff_generated_vs_symbolic']:.2e} N m",
                  f"  max relative |C float - C double|: {figures['max_rel_diff_generated_float']:.2e}"]
    else:
        lines.append("  generated C: not run (it is built for the default m and p, or no C compiler)")
    return "\n".join(lines)
