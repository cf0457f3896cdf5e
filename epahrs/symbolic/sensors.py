"""Sensor models (paper eqs. 15-18, docs/estimator.md), shared by simulator and estimator.

- gyro:          ω_G = ω + υ + η_G,      υ̇ = −υ/τ + η_υ         (eqs. 15-16)
- accelerometer: b_A = C(q)(a − g) + η_A                         (eq. 17)
- magnetometer:  b_M = C(q) h_M + η_M                            (eq. 18)

``g`` and ``h_M`` are given in the navigation frame, which is therefore a parameter:
see :func:`gravity` and :func:`magnetic_field`.
"""

from __future__ import annotations

import math

import numpy as np

from .quaternion import numeric, rotate_to_body

G0 = 9.81  #: gravity magnitude used by the scenarios, m/s²
FRAMES = ("NED", "ENU")


def _check_frame(frame):
    if frame not in FRAMES:
        raise ValueError(f"frame must be one of {FRAMES}, got {frame!r}")


def gravity(frame="NED", g0=G0):
    """Gravity vector in N: NED ``[0, 0, g0]``, ENU ``[0, 0, −g0]``."""
    _check_frame(frame)
    return np.array([0.0, 0.0, g0 if frame == "NED" else -g0])


def magnetic_field(frame="NED", dip_deg=60.0, norm=1.0):
    """Earth field in N with the given dip (inclination, positive down).

    NED: ``[h_N, 0, h_D]``; ENU: ``[0, h_N, −h_D]`` (north and vertical only).
    """
    _check_frame(frame)
    dip = math.radians(dip_deg)
    h_n, h_d = norm * math.cos(dip), norm * math.sin(dip)
    return np.array([h_n, 0.0, h_d]) if frame == "NED" else np.array([0.0, h_n, -h_d])


@numeric
def accelerometer(q, a, g):
    """Noise-free accelerometer ``C(q)(a − g)`` (eq. 17): specific force in B."""
    return rotate_to_body(q, a - g)


@numeric
def magnetometer(q, h):
    """Noise-free magnetometer ``C(q) h_M`` (eq. 18)."""
    return rotate_to_body(q, h)


@numeric
def gyroscope(omega, bias):
    """Noise-free gyro ``ω + υ`` (eq. 15)."""
    return omega + bias


def gauss_markov(tau, dt, sigma_drive):
    """Exact discretisation of ``υ̇ = −υ/τ + η_υ`` (eq. 16) over ``dt``.

    Returns ``(phi, sigma_d)``: ``υ⁺ = phi υ + w`` with ``w ~ N(0, sigma_d²)``, where
    ``sigma_drive`` is the spectral density (rad/s/√s) of ``η_υ``. ``tau = inf`` is a
    random walk.
    """
    if math.isinf(tau):
        return 1.0, sigma_drive * math.sqrt(dt)
    phi = math.exp(-dt / tau)
    return phi, sigma_drive * math.sqrt(tau / 2 * (1 - phi**2))
