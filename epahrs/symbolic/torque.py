"""Driver-torque estimator of the paper's eqs. 22-23 (docs/torque.md).

    Γ̂ = G⁻¹(z) · G_c(z) · (Γ_LZ(z) − H(z) Γ_Mot(z))                    (eq. 23)

``G`` (driver torque → column torque) and ``H`` (assist-motor torque → column
torque) are discrete transfer functions of a steering column (:class:`ColumnModel`),
sampled with zero-order hold by python-control. ``G⁻¹`` is improper by the relative
degree ``r`` of ``G``; the correction ``G_c(z) = ((1 − p)/(z − p))^m`` (unit DC gain,
relative degree ``m ≥ r``) makes ``G⁻¹ G_c`` proper. Since ``G`` and ``H`` share their
denominator ``A`` (one plant), ``G = B_G/A``, ``H = B_H/A``, and eq. 23 is one
two-input difference equation

    D(z) Γ̂ = N_LZ(z) Γ_LZ + N_Mot(z) Γ_Mot,
    D = B_G (z − p)^m,  N_LZ = A (1 − p)^m,  N_Mot = −B_H (1 − p)^m,

built here from polynomial coefficient vectors in CasADi and run as a CasADi
Function (:func:`step_function`), which is what is exported to C.
"""

from __future__ import annotations

import dataclasses
import functools

import casadi as ca
import control as ct
import numpy as np


@dataclasses.dataclass(frozen=True)
class ColumnModel:
    """Electric power steering column, two inertias on a torsion bar (SI units).

    Steering wheel:  J_w θ̈_w = Γ_d − k_t (θ_w − θ_c) − c_t (ω_w − ω_c) − b_w ω_w
    Column + motor:  J_c θ̈_c = k_t (θ_w − θ_c) + c_t (ω_w − ω_c) + N Γ_Mot − k_r θ_c − b_c ω_c
    Measured column (torsion-bar) torque: Γ_LZ = k_t (θ_w − θ_c) + c_t (ω_w − ω_c).

    ``J_c`` includes the motor's inertia seen through the gearbox, ``N² J_m``.
    """

    j_wheel: float = 0.04  #: kg m², steering wheel
    k_torsion: float = 115.0  #: N m/rad, torsion bar (≈ 2 N m/°)
    c_torsion: float = 0.1  #: N m s/rad, torsion bar damping
    b_wheel: float = 0.01  #: N m s/rad, wheel bearing friction
    j_column: float = 0.05  #: kg m², column, pinion and rack
    j_motor: float = 3e-4  #: kg m², assist motor rotor
    gear_ratio: float = 16.0  #: worm gear, motor → column
    b_column: float = 2.0  #: N m s/rad, column damping (rack, tyres)
    k_road: float = 100.0  #: N m/rad, self-aligning stiffness at the column
    ts: float = 5e-3  #: s, sample time (see README: at 1 ms the poles crowd z = 1)

    def continuous(self):
        """State space ``x = [θ_w, ω_w, θ_c, ω_c]``, inputs ``[Γ_d, Γ_Mot]``, output Γ_LZ."""
        jw, kt, ct_, bw = self.j_wheel, self.k_torsion, self.c_torsion, self.b_wheel
        jc = self.j_column + self.gear_ratio**2 * self.j_motor
        A = np.array([
            [0, 1, 0, 0],
            [-kt / jw, -(ct_ + bw) / jw, kt / jw, ct_ / jw],
            [0, 0, 0, 1],
            [kt / jc, ct_ / jc, -(kt + self.k_road) / jc, -(ct_ + self.b_column) / jc],
        ])
        B = np.array([[0, 0], [1 / jw, 0], [0, 0], [0, self.gear_ratio / jc]])
        C = np.array([[kt, ct_, -kt, -ct_]])
        return ct.ss(A, B, C, np.zeros((1, 2)))

    def discrete(self):
        """The plant sampled with zero-order hold (python-control)."""
        return ct.sample_system(self.continuous(), self.ts, method="zoh")

    def transfer_functions(self):
        """``(G, H)`` as discrete ``control.TransferFunction``."""
        sysd = self.discrete()
        tf = ct.ss2tf(sysd)
        G = ct.tf(tf.num[0][0], tf.den[0][0], self.ts)
        H = ct.tf(tf.num[0][1], tf.den[0][1], self.ts)
        return G, H


def _trim(c):
    """Drop leading (highest-power) zeros of a coefficient vector."""
    c = np.atleast_1d(np.asarray(c, dtype=float))
    nz = np.nonzero(np.abs(c) > 1e-14 * np.abs(c).max())[0]
    return c[nz[0]:] if len(nz) else np.zeros(1)


def poly_mul(a, b):
    """Product of two polynomials in ``z`` given as coefficient columns, highest power
    first (CasADi: works on DM and SX)."""
    a, b = ca.DM(a) if not isinstance(a, (ca.SX, ca.MX)) else a, ca.DM(b) if not isinstance(b, (ca.SX, ca.MX)) else b
    n, m = a.shape[0], b.shape[0]
    out = [0] * (n + m - 1)
    for i in range(n):
        for j in range(m):
            out[i + j] = out[i + j] + a[i] * b[j]
    return ca.vertcat(*out)


def poly_pow(a, m):
    out = ca.DM([1.0])
    for _ in range(m):
        out = poly_mul(out, a)
    return out


@dataclasses.dataclass(frozen=True)
class TorqueEstimator:
    """Coefficients of eq. 23 as one difference equation (see the module docstring).

    ``den`` is monic, highest power first; ``num_lz``, ``num_mot`` are padded to its
    length. Use :func:`design` to build it."""

    den: np.ndarray
    num_lz: np.ndarray
    num_mot: np.ndarray
    relative_degree: int  #: r of G
    m: int
    p: float
    ts: float

    @property
    def order(self):
        return len(self.den) - 1

    def lag_s(self):
        """DC group delay of G_c: ``m Ts / (1 − p)`` (each section ``1/(1 − p)`` samples)."""
        return self.m * self.ts / (1 - self.p)


def design(G, H, m=None, p=0.7):
    """Build eq. 23 for discrete ``G``, ``H`` (control.TransferFunction, same ``dt``).

    Raises ``ValueError`` for a non-minimum-phase ``G`` (zeros on or outside the unit
    circle: ``G⁻¹`` is unstable), ``m`` below the relative degree of ``G`` (the
    estimator would be improper), or ``p`` outside [0, 1).
    """
    if not 0 <= p < 1:
        raise ValueError(f"p must be in [0, 1) for a stable G_c with unit DC gain, got {p}")
    b_g, a = _trim(G.num[0][0]), _trim(G.den[0][0])
    b_h, a_h = _trim(H.num[0][0]), _trim(H.den[0][0])
    if G.dt != H.dt or not G.dt:
        raise ValueError("G and H must be discrete with the same sample time")
    if len(a_h) != len(a) or not np.allclose(a_h / a_h[0], a / a[0], rtol=1e-9, atol=1e-12):
        raise ValueError("G and H must share their denominator (one plant)")
    zeros = np.roots(b_g) if len(b_g) > 1 else np.array([])
    if np.any(np.abs(zeros) >= 1):
        raise ValueError(f"G is non-minimum-phase (zeros {np.round(zeros[np.abs(zeros) >= 1], 6)} on or "
                         "outside the unit circle): G⁻¹ has no stable realisation")
    r = len(a) - len(b_g)
    m = r if m is None else m
    if not isinstance(m, (int, np.integer)) or m < r:
        raise ValueError(f"m = {m} is below the relative degree r = {r} of G: G⁻¹ G_c would be improper")
    scale = a[0] / a_h[0]
    gc_den = poly_pow(ca.DM([1.0, -p]), m)
    den = poly_mul(ca.DM(b_g), gc_den)
    num_lz = ca.DM(a) * (1 - p) ** m
    num_mot = -ca.DM(b_h * scale) * (1 - p) ** m
    lead = float(den[0])
    den, num_lz, num_mot = (np.array(v, dtype=float).ravel() / lead for v in (den, num_lz, num_mot))
    pad = len(den)
    num_lz = np.concatenate([np.zeros(pad - len(num_lz)), num_lz])
    num_mot = np.concatenate([np.zeros(pad - len(num_mot)), num_mot])
    return TorqueEstimator(den, num_lz, num_mot, r, int(m), float(p), float(G.dt))


def balanced_realization(est: TorqueEstimator):
    """A balanced state-space realisation ``(A, B, C, D)`` of the difference equation
    (inputs ``[Γ_LZ, Γ_Mot]``): equal, diagonal controllability and observability
    Gramians (square-root balancing of the observable canonical form). With poles
    close to ``z = 1`` the polynomial (direct-form) version loses precision, in float
    badly (measured: 2.6e-4 relative where 1e-4 is needed); the balanced one does not.

    The realisation (not the system it realises) is ill-conditioned: one ulp of one
    coefficient moves its entries by 1e-10, and so do the ulps by which LAPACK's
    results differ between CPUs. So that the generated C is the same on every machine
    that computes the same coefficients, the balancing is done in 50-digit arithmetic
    (mpmath, no LAPACK), then rounded to double.
    """
    import mpmath as mp

    with mp.workdps(50):
        def coeffs(v):
            return [mp.mpf(float(c)) for c in v]

        n = est.order
        a, b_lz, b_mot = coeffs(est.den), coeffs(est.num_lz), coeffs(est.num_mot)
        A = mp.zeros(n, n)
        for i in range(n):
            A[i, 0] = -a[i + 1]
            if i + 1 < n:
                A[i, i + 1] = 1
        B = mp.matrix([[b[i + 1] - b[0] * a[i + 1] for b in (b_lz, b_mot)] for i in range(n)])
        C = mp.zeros(1, n)
        C[0, 0] = 1

        def lyapunov(F, Q):
            """``W = F W Fᵀ + Q``, as the linear system ``(I − F ⊗ F) vec W = vec Q``."""
            K = mp.eye(n * n)
            for i in range(n):
                for j in range(n):
                    for k in range(n):
                        for m in range(n):
                            K[i * n + j, k * n + m] -= F[i, k] * F[j, m]
            w = mp.lu_solve(K, mp.matrix([Q[i, j] for i in range(n) for j in range(n)]))
            W = mp.matrix(n, n)
            for i in range(n):
                for j in range(n):
                    W[i, j] = (w[i * n + j] + w[j * n + i]) / 2
            return W

        lc, lo = mp.cholesky(lyapunov(A, B * B.T)), mp.cholesky(lyapunov(A.T, C.T * C))
        u, sig, vt = mp.svd_r(lo.T * lc)
        root = mp.diag([1 / mp.sqrt(x) for x in sig])
        T, T_inv = lc * vt.T * root, root * u.T * lo.T
        out = [T_inv * A * T, T_inv * B, C * T]
        as_np = [np.array(M.tolist(), dtype=float) for M in out]
    D = np.array([[est.num_lz[0], est.num_mot[0]]])
    return (*as_np, D)


def step_function(est: TorqueEstimator, name="epahrs_torque_kernel_step"):
    """``(state⁺, Γ̂) = step(state, Γ_LZ, Γ_Mot)``: ``x⁺ = A x + B u``, ``Γ̂ = C x + D u``
    in the balanced realisation of :func:`balanced_realization`."""
    A, B, C, D = balanced_realization(est)
    n = est.order
    s = ca.SX.sym("state", n)
    u_lz, u_mot = ca.SX.sym("gamma_lz"), ca.SX.sym("gamma_mot")
    u = ca.vertcat(u_lz, u_mot)
    y = ca.mtimes(ca.DM(C), s) + ca.mtimes(ca.DM(D), u)
    nxt = ca.mtimes(ca.DM(A), s) + ca.mtimes(ca.DM(B), u)
    return ca.Function(name, [s, u_lz, u_mot], [nxt, y], ["state", "gamma_lz", "gamma_mot"],
                       ["state_next", "gamma_hat"])


@functools.lru_cache(maxsize=None)
def default_estimator(m=None, p=0.7):
    G, H = ColumnModel().transfer_functions()
    return design(G, H, m=m, p=p)
