"""Initialisation from one accelerometer/magnetometer sample (TRIAD, dip).

Written once for Python and C: the estimator's ``init`` and the generated
``epahrs_init`` evaluate these expressions.
"""

from __future__ import annotations

import casadi as ca

from .quaternion import from_matrix, normalize, numeric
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


def level_axis(acc):
    """A stand-in for the magnetometer at a start without one: the body's x axis (its
    y axis where x is within 26° of ``acc``) made orthogonal to ``acc``, so that
    :func:`triad` with N's x axis as the field starts at heading zero."""
    u = normalize(acc)
    axis = ca.if_else(ca.fabs(u[0]) < 0.9, ca.vertcat(1, 0, 0), ca.vertcat(0, 1, 0))
    return axis - ca.dot(axis, u) * u


def _frame(up, m):
    east = normalize(ca.cross(m, up))
    return ca.horzcat(up, east, ca.cross(up, east))


@numeric
def triad(acc, mag, h, up_n):
    """Attitude (body → N) that aligns the measured up (``acc``) exactly and the
    measured field ``mag`` in azimuth with the reference ``h``."""
    R = _frame(up_n, normalize(h)) @ _frame(normalize(acc), normalize(mag)).T
    return from_matrix(R)
