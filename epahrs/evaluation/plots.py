"""Figures: the paper's scenarios (Figs. 2 and 4: truth, estimate, prediction, errors),
the torque estimator, the BROAD bench, and a run of `epahrs run`."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..outputs import save_figure  # noqa: E402
from .metrics import CONVERGENCE_DEG, error_angles  # noqa: E402


def _aligned(q, ref):
    """``q`` with each row's sign chosen to match ``ref`` (q and −q are one attitude)."""
    return q * np.where(np.sum(q * ref, axis=1, keepdims=True) < 0, -1.0, 1.0)


def scenario_figure(scn, estimates, main, path):
    """One PNG: quaternion and acceleration (true, estimated, predicted) of the
    method ``main``, and the total error of every method over time (log scale)."""
    rec = scn.recording
    t = rec.t
    est = estimates[main]
    fig = plt.figure(figsize=(13, 9), constrained_layout=True)
    grid = fig.add_gridspec(3, 4)
    q_est, q_hat = _aligned(est.q, rec.q), _aligned(est.xhat[:, 0:4], rec.q)
    for i in range(4):
        ax = fig.add_subplot(grid[0, i])
        ax.plot(t, rec.q[:, i], "k", lw=1.5, label="true")
        ax.plot(t, q_est[:, i], "C0", lw=1, label="estimated")
        ax.plot(t, q_hat[:, i], "C1--", lw=0.8, label="predicted")
        ax.set_title(f"q{i}")
        ax.set_xlabel("t [s]")
        if i == 0:
            ax.legend(fontsize=8)
    for i, axis in enumerate("xyz"):
        ax = fig.add_subplot(grid[1, i])
        ax.plot(t, rec.a[:, i], "k", lw=1.5, label="true a")
        ax.plot(t, est.a[:, i], "C0", lw=1, label="estimated a")
        ax.plot(t, est.xhat[:, 4 + i], "C1--", lw=0.8, label="predicted a")
        ax.set_title(f"a_{axis} [m/s²]")
        ax.set_xlabel("t [s]")
        if i == 0:
            ax.legend(fontsize=8)
    ax = fig.add_subplot(grid[1, 3])
    for i, axis in enumerate("xyz"):
        ax.plot(t, rec.bias[:, i], "k", lw=1)
        ax.plot(t, est.bias[:, i], f"C{i}", lw=1, label=f"υ_{axis}")
    ax.set_title("gyro bias, true (black) and estimated [rad/s]")
    ax.set_xlabel("t [s]")
    ax.legend(fontsize=8)
    ax = fig.add_subplot(grid[2, :])
    for k, (name, e) in enumerate(estimates.items()):
        total = error_angles(e.q, rec.q)[0]
        ax.semilogy(t, np.maximum(total, 1e-3), f"C{k}", lw=1, label=name)
    ax.axhline(CONVERGENCE_DEG, color="grey", ls=":", lw=1)
    ax.set_ylim(1e-2, 200)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("total error [deg]")
    ax.legend(fontsize=8, ncol=3)
    fig.suptitle(f"{scn.name}: {scn.description} ({main})")
    save_figure(fig, path)
    plt.close(fig)
    return path


def torque_figure(series, figures, path):
    """Driver torque, true and reconstructed; the measured column and motor torques;
    and the reconstruction error."""
    t = series["t"]
    fig, axes = plt.subplots(3, 1, figsize=(11, 8), sharex=True, constrained_layout=True)
    axes[0].plot(t, series["driver"], "k", lw=1.5, label="driver torque (true)")
    axes[0].plot(t, series["symbolic"], "C0", lw=1, label="estimate, eq. 23 (symbolic)")
    if "c_float" in series:
        axes[0].plot(t, series["c_float"], "C1--", lw=0.8, label="estimate, generated C (float)")
    axes[0].set_ylabel("N m")
    axes[0].legend(fontsize=8)
    axes[1].plot(t, series["column"], "C2", lw=1, label="column torque Γ_LZ (measured)")
    axes[1].plot(t, series["motor"], "C3", lw=1, label="assist-motor torque Γ_Mot")
    axes[1].set_ylabel("N m")
    axes[1].legend(fontsize=8)
    axes[2].plot(t, series["symbolic"] - series["driver"], "C0", lw=1)
    axes[2].set_ylabel("estimate − true [N m]")
    axes[2].set_xlabel("t [s]")
    fig.suptitle(f"Driver-torque estimator: m = {figures['m']}, p = {figures['p']:g}, Ts = {figures['ts'] * 1e3:g} ms, "
                 f"lag {figures['lag_s'] * 1e3:.1f} ms")
    save_figure(fig, path)
    plt.close(fig)
    return path


def bench_figure(res, path):
    """One bar chart per group: total, heading and inclination RMSE per estimator."""
    groups = list(res["groups"])
    names = list(res["groups"][groups[0]])
    fig, axes = plt.subplots(1, len(groups), figsize=(5 * len(groups), 4.5), constrained_layout=True, squeeze=False)
    x = np.arange(len(names))
    for ax, group in zip(axes[0], groups):
        for k, (key, label) in enumerate((("total_rmse_deg", "total"), ("heading_rmse_deg", "heading"),
                                          ("inclination_rmse_deg", "inclination"))):
            ax.bar(x + (k - 1) * 0.27, [min(res["groups"][group][n][key], 30) for n in names], 0.27, label=label)
        ax.set_xticks(x, names, rotation=45, ha="right")
        ax.set_ylabel("RMSE [deg] (clipped at 30)")
        ax.set_title(f"BROAD, {group}")
        ax.legend(fontsize=8)
    save_figure(fig, path)
    plt.close(fig)
    return path


def euler_deg(q):
    """ZYX Euler angles (roll, pitch, yaw) in degrees of unit quaternions (N, 4), the
    formulas of ``quaternion.to_euler`` in numpy."""
    q0, q1, q2, q3 = q.T
    roll = np.arctan2(2 * (q0 * q1 + q2 * q3), 1 - 2 * (q1**2 + q2**2))
    pitch = np.arcsin(np.clip(2 * (q0 * q2 - q3 * q1), -1, 1))
    yaw = np.arctan2(2 * (q0 * q3 + q1 * q2), 1 - 2 * (q2**2 + q3**2))
    return np.degrees(np.column_stack([roll, pitch, yaw]))


def _shade_calibration(ax, t, state):
    """The calibration's decisions on ``ax``: refused fits shaded, moves and returns as
    vertical lines (``toolkit.calibration.STATES``: 2 accepted, 3 rejected, 4 reverted)."""
    refused = state == 3
    ax.fill_between(t, 0, 1, where=refused, transform=ax.get_xaxis_transform(), color="C3", alpha=0.15, lw=0,
                    label="fit refused (disturbance)")
    for code, color, label in ((2, "C2", "offset moved"), (4, "C1", "offset returned")):
        for i, k in enumerate(np.flatnonzero(state == code)):
            ax.axvline(t[k], color=color, lw=0.6, label=label if i == 0 else None)
    ax.legend(fontsize=8, loc="upper right")


def run_figure(name, t, q, bias, path, q_ref=None, cal_state=None):
    """One PNG of a run (``epahrs run --plot``): roll, pitch and yaw over time (and the
    reference's, when the log has one), and the estimated gyro bias (unless ``bias`` is
    ``None``: a model without one); with ``cal_state`` (the magnetometer calibration's
    state per sample, ``toolkit.calibration.STATES``, when it runs) the yaw panel shades
    the samples where a fit was refused as a disturbance and marks the offset's moves
    and returns."""
    rows = 3 if bias is None else 4
    fig, axes = plt.subplots(rows, 1, figsize=(11, 2.5 * rows), sharex=True, constrained_layout=True)
    rpy = euler_deg(q)
    ref = None if q_ref is None else euler_deg(q_ref)
    for i, label in enumerate(("roll", "pitch", "yaw")):
        ax = axes[i]
        if ref is not None:
            ax.plot(t, ref[:, i], "k", lw=1.2, label="reference")
        ax.plot(t, rpy[:, i], "C0", lw=0.9, label="epahrs")
        ax.set_ylabel(f"{label} [deg]")
        if i == 0:
            ax.legend(fontsize=8, loc="upper right")
    if cal_state is not None and np.any(cal_state):
        _shade_calibration(axes[2], t, np.asarray(cal_state).ravel())
    if bias is not None:
        for i, axis in enumerate("xyz"):
            axes[3].plot(t, np.degrees(bias[:, i]), f"C{i}", lw=0.9, label=f"b_{axis}")
        axes[3].set_ylabel("gyro bias [deg/s]")
        axes[3].legend(fontsize=8, loc="upper right")
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"{name}: attitude (ZYX Euler angles, body → N)" + ("" if bias is None else " and gyro bias"))
    save_figure(fig, path)
    plt.close(fig)
    return path
