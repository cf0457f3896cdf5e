"""Baselines the paper compares with (docs/estimator.md, "Baselines"), from the same symbolic blocks.

- MEKF: multiplicative EKF (Lefferts, Markley, Shuster 1982), nominal ``[q, υ]``,
  error state ``[δθ, δυ]`` with ``q_true = q ⊗ exp(δθ/2)`` (δθ in the body frame).
- AEKF: additive EKF on ``[q, υ]`` (7 states) with renormalisation after each update.

Both take the gyro as input and the accelerometer and (unit) magnetometer as vector
measurements of ``−g`` and ``h``, i.e. they assume no inertial acceleration: that is
the contrast with eq. 19, whose state holds ``a``. Noise settings are a vector
``noise = [σ_gyr, σ_acc, σ_mag, σ_bias, bias_rate]``: per-sample standard
deviations (rad/s, m/s², unit field), the per-sample bias drive (rad/s), and the
Gauss-Markov decay rate 1/τ of eq. 16 (1/s).
"""

from __future__ import annotations

import functools

import casadi as ca

from . import quaternion as quat
from .kinematics import step as kinematic_step
from .scalar import exp_neg

NOISE_NAMES = ("sigma_gyr", "sigma_acc", "sigma_mag", "sigma_bias", "bias_rate")


def _measurement_inputs():
    return (ca.SX.sym("gyr", 3), ca.SX.sym("acc", 3), ca.SX.sym("mag", 3), ca.SX.sym("dt"),
            ca.SX.sym("g", 3), ca.SX.sym("h", 3), ca.SX.sym("noise", len(NOISE_NAMES)))


def _noise(noise):
    return {name: noise[i] for i, name in enumerate(NOISE_NAMES)}


def _kalman_update(x_err_size, P, H, r, R):
    """Joseph-form update; returns the correction and the new covariance."""
    S = H @ P @ H.T + R
    K = ca.solve(S.T, (P @ H.T).T).T
    I_KH = ca.DM.eye(x_err_size) - K @ H
    return K @ r, I_KH @ P @ I_KH.T + K @ R @ K.T


def _measurement_noise(nz):
    return ca.diag(ca.vertcat(ca.repmat(nz["sigma_acc"] ** 2, 3, 1), ca.repmat(nz["sigma_mag"] ** 2, 3, 1)))


@functools.lru_cache(maxsize=None)
def mekf_function():
    """``(q⁺, υ⁺, P⁺) = mekf(q, υ, P, gyr, acc, mag, dt, g, h, noise)``; P is 6×6."""
    q, b, P = ca.SX.sym("q", 4), ca.SX.sym("b", 3), ca.SX.sym("P", 6, 6)
    gyr, acc, mag, dt, g, h, noise = _measurement_inputs()
    nz = _noise(noise)
    omega = gyr - b
    decay = exp_neg(dt * nz["bias_rate"])
    # Prediction: nominal by eq. 9; error state δθ⁺ = C(exp(½ωΔt)) δθ − Δt δυ.
    q_p = kinematic_step(q, omega, dt)
    b_p = decay * b
    Phi = ca.blockcat([[quat.dcm(quat.exp(0.5 * dt * omega)), -dt * ca.DM.eye(3)],
                       [ca.DM.zeros(3, 3), decay * ca.DM.eye(3)]])
    Q = ca.diag(ca.vertcat(ca.repmat((nz["sigma_gyr"] * dt) ** 2, 3, 1), ca.repmat(nz["sigma_bias"] ** 2, 3, 1)))
    P_p = Phi @ P @ Phi.T + Q
    # Update: b = C(q) r, and C(q ⊗ δq) r ≈ b + [b×] δθ.
    b_acc = quat.rotate_to_body(q_p, -g)
    b_mag = quat.rotate_to_body(q_p, h)
    H = ca.blockcat([[quat.skew(b_acc), ca.DM.zeros(3, 3)], [quat.skew(b_mag), ca.DM.zeros(3, 3)]])
    r = ca.vertcat(acc - b_acc, mag / ca.norm_2(mag) - b_mag)
    dx, P_u = _kalman_update(6, P_p, H, r, _measurement_noise(nz))
    q_u = quat.normalize(quat.product(q_p, quat.exp(0.5 * dx[0:3])))
    P_u = 0.5 * (P_u + P_u.T)
    return ca.Function("mekf", [q, b, P, gyr, acc, mag, dt, g, h, noise], [q_u, b_p + dx[3:6], P_u],
                       ["q", "b", "P", "gyr", "acc", "mag", "dt", "g", "h", "noise"], ["q_next", "b_next", "P_next"])


@functools.lru_cache(maxsize=None)
def aekf_function():
    """``(q⁺, υ⁺, P⁺) = aekf(q, υ, P, gyr, acc, mag, dt, g, h, noise)``; P is 7×7."""
    q, b, P = ca.SX.sym("q", 4), ca.SX.sym("b", 3), ca.SX.sym("P", 7, 7)
    gyr, acc, mag, dt, g, h, noise = _measurement_inputs()
    nz = _noise(noise)
    x = ca.vertcat(q, b)
    decay = exp_neg(dt * nz["bias_rate"])
    f = ca.vertcat(quat.product(q, quat.exp(0.5 * dt * (gyr - b))), decay * b)
    F = ca.jacobian(f, x)
    G = ca.jacobian(f, gyr)
    Q = (nz["sigma_gyr"] ** 2) * (G @ G.T) + ca.diagcat(ca.DM.zeros(4, 4), nz["sigma_bias"] ** 2 * ca.DM.eye(3))
    F_f = ca.Function("F", [x, gyr, dt, noise], [f, F, Q])
    x_p, F_n, Q_n = F_f(x, gyr, dt, noise)
    P_p = F_n @ P @ F_n.T + Q_n
    xs = ca.SX.sym("xs", 7)
    h_expr = ca.vertcat(quat.rotate_to_body(xs[0:4], -g), quat.rotate_to_body(xs[0:4], h))
    h_f = ca.Function("h", [xs, g, h], [h_expr, ca.jacobian(h_expr, xs)])
    h_p, H = h_f(x_p, g, h)
    r = ca.vertcat(acc, mag / ca.norm_2(mag)) - h_p
    dx, P_u = _kalman_update(7, P_p, H, r, _measurement_noise(nz))
    x_u = x_p + dx
    P_u = 0.5 * (P_u + P_u.T)
    return ca.Function("aekf", [q, b, P, gyr, acc, mag, dt, g, h, noise], [quat.normalize(x_u[0:4]), x_u[4:7], P_u],
                       ["q", "b", "P", "gyr", "acc", "mag", "dt", "g", "h", "noise"], ["q_next", "b_next", "P_next"])
