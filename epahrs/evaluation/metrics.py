"""Error metrics: total, inclination and heading angles, RMSE, convergence time.

Error quaternion in the navigation frame ``q_e = q_est ⊗ q̄_true`` (eq. 8), split as
in the BROAD benchmark into a heading part about the vertical axis ``z`` (both NED
and ENU have a vertical ``z``) and an inclination part about a horizontal axis.
"""

from __future__ import annotations

import numpy as np

CONVERGENCE_DEG = 2.0  #: a method has converged once its total error stays below this


def _error_quaternions(q_est, q_ref):
    q_est, q_ref = np.atleast_2d(q_est), np.atleast_2d(q_ref)
    w1, v1 = q_est[:, :1], q_est[:, 1:]
    w2, v2 = q_ref[:, :1], -q_ref[:, 1:]
    w = w1 * w2 - np.sum(v1 * v2, axis=1, keepdims=True)
    v = w1 * v2 + w2 * v1 + np.cross(v1, v2)
    return np.hstack([w, v])


def error_angles(q_est, q_ref):
    """``(total, inclination, heading)`` error angles in degrees, per sample."""
    qe = _error_quaternions(q_est, q_ref)
    qe /= np.linalg.norm(qe, axis=1, keepdims=True)
    w, z = np.abs(qe[:, 0]), np.abs(qe[:, 3])
    # 2·acos(|w|) and 2·acos(√(w² + z²)) of the BROAD metric, written with atan2
    # (equal for a unit q_e, and accurate for small errors).
    total = 2 * np.arctan2(np.linalg.norm(qe[:, 1:], axis=1), w)
    heading = 2 * np.arctan2(z, w)
    incl = 2 * np.arctan2(np.hypot(qe[:, 1], qe[:, 2]), np.hypot(w, z))
    return np.degrees(total), np.degrees(incl), np.degrees(heading)


def rmse(values, mask=None):
    """Root-mean-square over the finite values (where ``mask`` is true)."""
    values = np.asarray(values, dtype=float)
    if mask is not None:
        values = values[np.asarray(mask, dtype=bool)]
    return float(np.sqrt(np.nanmean(values**2)))


def convergence_time(t, total_deg, threshold=CONVERGENCE_DEG):
    """First time after which the total error stays below ``threshold``; ``None``
    if it is not below it at the last sample."""
    above = np.nonzero(np.asarray(total_deg) >= threshold)[0]
    if len(above) == 0:
        return float(t[0])
    if above[-1] == len(t) - 1:
        return None
    return float(t[above[-1] + 1])


def summary(t, q_est, q_ref, score_from):
    """The table's figures for one run: RMSEs (deg) over ``t ≥ score_from`` and the
    convergence time (s from the start)."""
    total, incl, head = error_angles(q_est, q_ref)
    mask = np.asarray(t) >= score_from
    ct = convergence_time(t, total)
    return {
        "rmse_total_deg": rmse(total, mask),
        "rmse_inclination_deg": rmse(incl, mask),
        "rmse_heading_deg": rmse(head, mask),
        "convergence_time_s": None if ct is None else ct - float(t[0]),
    }
