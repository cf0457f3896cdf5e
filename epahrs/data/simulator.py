"""Simulator of the sensor models of the paper's eqs. 15-18 (docs/estimator.md, "Sensor models").

The true body rate is held constant over each sample interval, so the truth is
propagated with the exact step of eq. 9 and a gyro sample describes exactly the
motion since the previous one (up to bias and noise). Everything is seeded.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..symbolic import quaternion as quat
from ..symbolic.sensors import gauss_markov, gravity, magnetic_field


def step(q, omega, dt):
    """The exact step of eq. 9 for a constant body rate: ``q ⊗ exp(½ ω Δt)``,
    renormalised (``symbolic.kinematics.step``, whose ``exp`` is a series; this one
    ``cos`` and ``sin``), on Python floats (numpy's calls cost more than the arithmetic
    on four numbers)."""
    vx, vy, vz = (0.5 * dt * float(w) for w in omega)
    angle = math.sqrt(vx * vx + vy * vy + vz * vz)
    e0 = math.cos(angle)
    if angle > 0:
        k = math.sin(angle) / angle
        vx, vy, vz = k * vx, k * vy, k * vz
    w, x, y, z = (float(c) for c in q)
    out = (w * e0 - (x * vx + y * vy + z * vz),
           w * vx + e0 * x + (y * vz - z * vy),
           w * vy + e0 * y + (z * vx - x * vz),
           w * vz + e0 * z + (x * vy - y * vx))
    norm = math.sqrt(sum(c * c for c in out))
    return np.array(out) / norm


def dcms(q):
    """(N, 3, 3) ``C(q)`` (N → body, eqs. 5, 14) of quaternions (N, 4), in numpy."""
    w, x, y, z = np.asarray(q, dtype=float).T
    return np.stack([np.stack([w * w + x * x - y * y - z * z, 2 * (x * y + w * z), 2 * (x * z - w * y)], -1),
                     np.stack([2 * (x * y - w * z), w * w - x * x + y * y - z * z, 2 * (y * z + w * x)], -1),
                     np.stack([2 * (x * z + w * y), 2 * (y * z - w * x), w * w - x * x - y * y + z * z], -1)], 1)


@dataclasses.dataclass(frozen=True)
class Noise:
    """Sensor noise and bias settings (per-sample standard deviations)."""

    gyr: float = 0.003  #: rad/s
    acc: float = 0.05  #: m/s²
    mag: float = 0.005  #: unit field
    bias0: tuple = (0.02, -0.015, 0.01)  #: rad/s, initial gyro bias υ(0)
    bias_tau: float = 100.0  #: s, Gauss-Markov time constant τ (eq. 16)
    bias_drive: float = 1e-5  #: rad/s/√s, spectral density of η_υ


@dataclasses.dataclass
class Recording:
    """A simulated (or real) run: truth and measurements, one row per sample."""

    t: np.ndarray  #: (N,) s
    dt: float  #: s
    q: np.ndarray  #: (N, 4) true attitude, body → N
    a: np.ndarray  #: (N, 3) true inertial acceleration in N
    omega: np.ndarray  #: (N, 3) true body rate over the interval ending at each sample
    bias: np.ndarray  #: (N, 3) true gyro bias
    gyr: np.ndarray  #: (N, 3) rad/s
    acc: np.ndarray  #: (N, 3) m/s²
    mag: np.ndarray  #: (N, 3) unit field
    g: np.ndarray  #: gravity in N
    h: np.ndarray  #: unit field in N
    frame: str = "NED"
    noise: Noise = dataclasses.field(default_factory=Noise)
    mag_offset: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))  #: hard iron, body frame


def simulate(omega_fn, accel_fn, duration, rate, q0=(1.0, 0.0, 0.0, 0.0), noise=Noise(),
             frame="NED", dip_deg=60.0, acc_offset_fn=None, mag_offset=(0.0, 0.0, 0.0), seed=0):
    """Simulate gyro, accelerometer and magnetometer along a trajectory.

    Args:
        omega_fn: ``t → ω`` body rate (rad/s), evaluated at interval midpoints.
        accel_fn: ``t → a`` inertial acceleration in N (m/s²).
        duration, rate: s and Hz. ``q0``: true attitude at ``t = 0``.
        acc_offset_fn: optional ``t → offset`` added to the accelerometer channels
            (body frame), as in the paper's experiment.
        mag_offset: a hard-iron offset added to the magnetometer (body frame, in units
            of the field's norm; DESIGN §13).
    """
    rng = np.random.default_rng(seed)
    dt = 1.0 / rate
    n = int(round(duration * rate)) + 1
    t = np.arange(n) * dt
    g, h = gravity(frame), magnetic_field(frame, dip_deg)
    phi, sigma_b = gauss_markov(noise.bias_tau, dt, noise.bias_drive)
    q = np.empty((n, 4))
    omega = np.empty((n, 3))
    bias = np.empty((n, 3))
    q[0] = quat.normalize(q0)
    omega[0] = omega_fn(0.0)
    bias[0] = noise.bias0
    for k in range(1, n):
        omega[k] = omega_fn(t[k] - dt / 2)
        q[k] = step(q[k - 1], omega[k], dt)
        bias[k] = phi * bias[k - 1] + sigma_b * rng.standard_normal(3)
    a = np.array([accel_fn(tk) for tk in t])
    C = dcms(q)
    acc = np.einsum("nij,nj->ni", C, a - g) + noise.acc * rng.standard_normal((n, 3))
    if acc_offset_fn is not None:
        acc += np.array([acc_offset_fn(tk) for tk in t])
    mag = np.einsum("nij,j->ni", C, h) + noise.mag * rng.standard_normal((n, 3)) + np.asarray(mag_offset, float)
    gyr = omega + bias + noise.gyr * rng.standard_normal((n, 3))
    return Recording(t, dt, q, a, omega, bias, gyr, acc, mag, g, h, frame, noise, np.asarray(mag_offset, float))
