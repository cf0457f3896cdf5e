"""The per-sample problem of eq. 19: IPOPT satisfies KKT, Newton-KKT reaches it."""

import casadi as ca
import numpy as np
import pytest

from epahrs import preset
from epahrs.estimator import NEWTON_ITERATIONS
from epahrs.symbolic import quaternion as quat
from epahrs.symbolic.problem import ipopt_solver, newton_function, problem_functions
from epahrs.symbolic.sensors import gravity, magnetic_field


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
    return xhat, y, config.params(h)


CASES = [(name, frame) for name in ("default", "paper") for frame in ("NED", "ENU")]


@pytest.mark.parametrize("name,frame", CASES)
def test_ipopt_solution_satisfies_kkt(name, frame):
    rng = np.random.default_rng(0)
    cfg = preset(name, frame=frame, mu=0.3)  # a strong measurement pull: a real optimisation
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


@pytest.mark.parametrize("name,frame", CASES)
@pytest.mark.parametrize("mu", [1e-3, 0.2, 0.5])
def test_newton_matches_ipopt(name, frame, mu):
    rng = np.random.default_rng(1)
    cfg = preset(name, frame=frame, mu=mu)
    solver, newton = ipopt_solver(), newton_function(NEWTON_ITERATIONS)
    worst = 0.0
    for _ in range(20):
        xhat, y, p = random_problem(rng, cfg)
        x_ip = np.array(solver(x0=xhat, p=ca.vertcat(xhat, y, p), lbg=0, ubg=0)["x"]).ravel()
        x_nt = np.array(newton(xhat, y, p)).ravel()
        worst = max(worst, np.abs(x_nt - x_ip).max())
    assert worst <= 1e-8
