"""The inertial acceleration scored against BROAD's optical positions (``epahrs bench
--acceleration``).

- The truth: the optical positions (``opt_pos``, m, in ENU, the frame of ``opt_quat``),
  gaps interpolated, low-passed without phase (a Butterworth of order
  :data:`ORDER` at :data:`LOWPASS_HZ`, forwards and backwards, ``scipy.signal.sosfiltfilt``),
  differentiated twice (central differences, ``numpy.gradient``).
- An estimate is low-passed alike, and scored as the RMS of the vector error over the
  movement samples (m/s²).
- The estimates: an estimator's reported acceleration in N, and for any attitude ``q``
  (an estimator's, or the optical reference) the acceleration it implies, ``C(q)ᵀ f + g``
  with ``f`` the accelerometer's specific force and ``g`` gravity in N.
"""

from __future__ import annotations

import numpy as np

LOWPASS_HZ = 5.0  #: the low-pass of truth and estimates alike
ORDER = 4  #: of the Butterworth, run forwards and backwards (zero phase, order 8 in all)
G0 = 9.81  #: m/s², gravity in ENU is (0, 0, −G0)


def lowpass(t, v):
    """``v`` (N, 3) low-passed at :data:`LOWPASS_HZ` without phase, at the rate of ``t``."""
    rate = 1.0 / float(np.median(np.diff(t)))
    if LOWPASS_HZ >= rate / 2:
        raise ValueError(f"the {LOWPASS_HZ:g} Hz low-pass needs more than {2 * LOWPASS_HZ:g} Hz, the log has {rate:.1f}")
    from scipy import signal  # imported here: 2 s that every command would pay at start

    sos = signal.butter(ORDER, LOWPASS_HZ, fs=rate, output="sos")
    return signal.sosfiltfilt(sos, np.asarray(v, dtype=float), axis=0)


def _filled(t, v):
    """``v`` with its NaN rows interpolated in time (held before the first finite row
    and after the last)."""
    v = np.array(v, dtype=float)
    ok = np.all(np.isfinite(v), axis=1)
    if ok.all():
        return v
    if ok.sum() < 2:
        raise ValueError("fewer than 2 finite samples to interpolate between")
    for i in range(3):
        v[:, i] = np.interp(t, t[ok], v[ok, i])
    return v


def true_acceleration(t, pos):
    """The reference's inertial acceleration in N (m/s²): :func:`lowpass` of the
    positions with gaps filled, differentiated twice."""
    p = lowpass(t, _filled(t, pos))
    return np.gradient(np.gradient(p, t, axis=0), t, axis=0)


def to_nav(q, v):
    """``C(q)ᵀ v`` row by row: body vectors ``v`` (N, 3) in N, ``q`` (N, 4) body → N."""
    w, u = q[:, :1], q[:, 1:]
    c = np.cross(u, v)
    return v + 2 * w * c + 2 * np.cross(u, c)


def from_attitude(q, acc, g0=G0):
    """The acceleration an attitude implies: ``C(q)ᵀ f + g``, ``g = (0, 0, −g0)`` (ENU)."""
    return to_nav(np.asarray(q, dtype=float), np.asarray(acc, dtype=float)) - np.array([0.0, 0.0, g0])


def rms_error(t, a_est, a_true, movement):
    """RMS of ``|lowpass(a_est) − a_true|`` over the ``movement`` samples (m/s²); NaN rows
    of ``a_est`` (where the reference attitude is missing) interpolated first."""
    err = np.linalg.norm(lowpass(t, _filled(t, a_est)) - a_true, axis=1)
    return float(np.sqrt(np.mean(err[np.asarray(movement, dtype=bool)] ** 2)))


def score_log(log, estimates):
    """``{name: RMS error (m/s²)}`` of each ``(N, 3)`` acceleration in N of
    ``estimates`` on ``log`` (which must have reference positions), and ``truth_rms``, the
    truth's own RMS over the movement samples."""
    if log.pos is None:
        raise ValueError(f"{log.name}: no reference positions (opt_pos) to score the acceleration against")
    truth = true_acceleration(log.t, log.pos)
    move = log.movement if log.movement is not None else np.ones(len(log), dtype=bool)
    out = {name: rms_error(log.t, a, truth, move) for name, a in estimates.items()}
    out["truth_rms"] = float(np.sqrt(np.mean(np.sum(truth[move] ** 2, axis=1))))
    return out
