"""Initialisation from one accelerometer/magnetometer sample (TRIAD, dip).

Written once for Python and C: the estimator's ``init`` and the generated
``epahrs_init`` evaluate these expressions.
"""

from __future__ import annotations

import casadi as ca

from .quaternion import normalize, numeric
from .scalar import smax


@numeric
def field_from_sample(acc, mag, up_n, north_n):
    """Unit reference field in N with the dip seen in one sample.

    ``sin(dip) = −û_B · m̂_B`` (dip positive down), ``h = cos(dip) n − sin(dip) u``
    with ``u`` the up and ``n`` the north unit vectors of N.
    """
    sin_dip = -ca.dot(normalize(acc), normalize(mag))
    cos_dip = ca.sqrt(smax(1 - sin_dip**2, 0))
    return cos_dip * north_n - sin_dip * up_n


def _frame(up, m):
    east = normalize(ca.cross(m, up))
    return ca.horzcat(up, east, ca.cross(up, east))


def matrix_to_quaternion(R):
    """Unit quaternion (``q0 ≥ 0``) of a body → N rotation matrix (Shepperd's
    method: the best-conditioned of four linear candidates, then one normalisation)."""
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    cands = [
        ca.vertcat(1 + tr, R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]),
        ca.vertcat(R[2, 1] - R[1, 2], 1 + 2 * R[0, 0] - tr, R[0, 1] + R[1, 0], R[0, 2] + R[2, 0]),
        ca.vertcat(R[0, 2] - R[2, 0], R[0, 1] + R[1, 0], 1 + 2 * R[1, 1] - tr, R[1, 2] + R[2, 1]),
        ca.vertcat(R[1, 0] - R[0, 1], R[0, 2] + R[2, 0], R[1, 2] + R[2, 1], 1 + 2 * R[2, 2] - tr),
    ]
    keys = [tr, R[0, 0], R[1, 1], R[2, 2]]
    best, best_key = cands[0], keys[0]
    for cand, key in zip(cands[1:], keys[1:]):
        better = key > best_key
        best = ca.if_else(better, cand, best)
        best_key = ca.if_else(better, key, best_key)
    q = normalize(best)
    return ca.if_else(q[0] < 0, -q, q)


@numeric
def triad(acc, mag, h, up_n):
    """Attitude (body → N) that aligns the measured up (``acc``) exactly and the
    measured field ``mag`` in azimuth with the reference ``h``."""
    R = _frame(up_n, normalize(h)) @ _frame(normalize(acc), normalize(mag)).T
    return matrix_to_quaternion(R)
