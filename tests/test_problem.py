"""The per-sample problem of eq. 19: IPOPT satisfies KKT; the closed-form Gauss-Newton
step equals the one automatic differentiation gives, and the embedded solver reaches
IPOPT's solution."""

import casadi as ca
import numpy as np
import pytest

from epahrs import preset
from epahrs.symbolic import quaternion as quat
from epahrs.symbolic.problem import gauss_newton_step, ldl_solve
from epahrs.symbolic.sensors import gravity, magnetic_field
from reference.dynamics import nominal_problem_function, runtime_vector
from reference.problem import _symbols, embedded_solve, ipopt_solver, problem_functions, residuals


DT = 0.01  #: s, the sample period of the random problems

#: Tilt time constants (s) at DT: per-sample gains k = 1 − e^(−DT/τ) of 0.004, 0.5 and
#: 0.8 (the paper's μ = 1e-3, 0.2 and 0.5 with unit weights).
TAUS = (2.5, DT / np.log(2.0), DT / np.log(5.0))


def problem(config, h, dt=DT):
    """The problem vector ``w`` of ``config`` at ``dt`` after the start-up."""
    return np.array(nominal_problem_function()(dt, runtime_vector(config, h))).ravel()


def random_problem(rng, config, prior_error_deg=3.0):
    """A prediction a few degrees from a random truth, and noisy measurements."""
    q_true = quat.normalize(rng.standard_normal(4))
    a_true = rng.standard_normal(3)
    g, h = gravity(config.frame), magnetic_field(config.frame, 60.0)
    y = np.concatenate([
        quat.rotate_to_body(q_true, a_true - g) + 0.05 * rng.standard_normal(3),
        quat.normalize(quat.rotate_to_body(q_true, h) + 0.01 * rng.standard_normal(3)),
    ])
    dq = quat.from_rotvec(np.radians(prior_error_deg) * quat.normalize(rng.standard_normal(3)))
    xhat = np.concatenate([quat.product(q_true, dq), a_true + 0.3 * rng.standard_normal(3)])
    return xhat, y, problem(config, h)


CASES = [(name, frame) for name in ("default", "scenarios", "paper") for frame in ("NED", "ENU")]


@pytest.mark.parametrize("name,frame", CASES)
def test_ipopt_solution_satisfies_kkt(name, frame):
    rng = np.random.default_rng(0)
    cfg = preset(name, frame=frame, tau_acc=TAUS[2])  # a strong measurement pull: a real optimisation
    solver, fns = ipopt_solver(), problem_functions()
    for _ in range(10):
        xhat, y, p = random_problem(rng, cfg)
        sol = solver(x0=xhat, p=ca.vertcat(xhat, y, p), lbg=0, ubg=0)
        assert solver.stats()["success"]
        x, lam = np.array(sol["x"]).ravel(), float(sol["lam_g"])
        assert abs(np.dot(x[:4], x[:4]) - 1) < 1e-12
        assert np.linalg.norm(np.array(fns["grad_lagrangian"](x, lam, xhat, y, p))) < 1e-9
        # A local minimum: f does not decrease along feasible perturbations.
        f0 = float(fns["f"](x, xhat, y, p))
        for _ in range(5):
            d = rng.standard_normal(7) * 1e-3
            xp = x + d
            xp[:4] /= np.linalg.norm(xp[:4])
            assert float(fns["f"](xp, xhat, y, p)) >= f0 - 1e-14


def ad_gauss_newton_step():
    """The reference: ``−(JᵀJ)⁻¹ Jᵀ r`` with ``J`` of :func:`residuals` along
    ``q ⊗ exp(½δ)``, ``a + δa`` by CasADi's automatic differentiation."""
    x, xhat, y, p = _symbols()
    d = ca.SX.sym("d", 6)
    r = residuals(ca.vertcat(quat.product(x[0:4], quat.exp(0.5 * d[0:3])), x[4:7] + d[3:6]), xhat, y, p)
    J = ca.substitute(ca.jacobian(r, d), d, ca.SX.zeros(6))
    r0 = ca.substitute(r, d, ca.SX.zeros(6))
    return ca.Function("ad_step", [x, xhat, y, p], [-ca.solve(J.T @ J, J.T @ r0)])


def test_ldl_solve_matches_numpy():
    rng = np.random.default_rng(3)
    A, b = ca.SX.sym("A", 4, 4), ca.SX.sym("b", 4)
    f = ca.Function("f", [A, b], [ldl_solve(A, b)])
    for _ in range(20):
        M = rng.standard_normal((4, 4))
        spd, rhs = M @ M.T + 0.1 * np.eye(4), rng.standard_normal(4)
        assert np.allclose(np.array(f(spd, rhs)).ravel(), np.linalg.solve(spd, rhs), rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("name,frame", CASES)
def test_closed_form_step_equals_automatic_differentiation(name, frame):
    """The blocks written out in gauss_newton_step (Schur complement, 3×3 LDLᵀ)
    against the generic 6×6 normal equations, from a point off the prediction."""
    rng = np.random.default_rng(2)
    x, xhat, y, p = _symbols()
    x_next, step2 = gauss_newton_step(x, xhat, y, p)
    ours = ca.Function("ours", [x, xhat, y, p], [x_next, step2])
    ref = ad_gauss_newton_step()
    cfg = preset(name, frame=frame, tau_acc=TAUS[1], w_mag=max(preset(name).w_mag, 0.5))
    for _ in range(20):
        xhat_v, y_v, p_v = random_problem(rng, cfg)
        x_v = np.concatenate([quat.product(xhat_v[:4], quat.from_rotvec(0.1 * rng.standard_normal(3))),
                              xhat_v[4:] + rng.standard_normal(3)])
        d = np.array(ref(x_v, xhat_v, y_v, p_v)).ravel()
        xn, s2 = (np.array(v).ravel() for v in ours(x_v, xhat_v, y_v, p_v))
        expected_q = quat.normalize(quat.product(x_v[:4], np.concatenate([[1.0], 0.5 * d[:3]])))
        assert s2[0] == pytest.approx(d[:3] @ d[:3], rel=1e-9)
        assert np.abs(xn[:4] - expected_q).max() <= 1e-12
        assert np.abs(xn[4:] - (x_v[4:] + d[3:])).max() <= 1e-9 * max(1.0, np.abs(d[3:]).max())


@pytest.mark.parametrize("name,frame", CASES)
@pytest.mark.parametrize("tau_acc", TAUS)
def test_embedded_solver_converges_to_ipopt(name, frame, tau_acc):
    """Run to a tight tolerance, the embedded solver reaches IPOPT's optimum; at the
    preset's tolerance it stops within the measured bound of it."""
    rng = np.random.default_rng(1)
    solver = ipopt_solver()
    tight = preset(name, frame=frame, tau_acc=tau_acc, solve_tol=1e-14, solve_max_iter=100)
    worst_tight = worst_default = 0.0
    for _ in range(20):
        xhat, y, p = random_problem(rng, tight)
        x_ip = np.array(solver(x0=xhat, p=ca.vertcat(xhat, y, p), lbg=0, ubg=0)["x"]).ravel()
        worst_tight = max(worst_tight, np.abs(embedded_solve(xhat, y, p)[0] - x_ip).max())
        p_default = problem(preset(name, frame=frame, tau_acc=tau_acc), p[10:13])
        worst_default = max(worst_default, np.abs(embedded_solve(xhat, y, p_default)[0][:4] - x_ip[:4]).max())
    print(f"{name} {frame} tau_acc={tau_acc:.3g}: tight {worst_tight:.1e}, default tolerance {worst_default:.1e}")
    assert worst_tight <= 1e-9
    assert worst_default <= 1e-4
