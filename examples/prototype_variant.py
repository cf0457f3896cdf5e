"""1. Prototype a variant of the estimator symbolically and solve it with IPOPT.

The variant: a Huber loss on the magnetometer residuals (quadratic below `DELTA`,
linear above), so a disturbed field pulls the estimate less. It is written with the
project's building blocks (`epahrs.symbolic.problem`) and solved with the same
IPOPT set-up as the reference estimator, on samples where a magnet disturbs the
magnetometer.

    python examples/prototype_variant.py
"""

import casadi as ca
import numpy as np

from epahrs import preset
from epahrs.symbolic import problem, quaternion as quat
from epahrs.symbolic.dynamics import nominal_problem_function
from epahrs.symbolic.sensors import gravity, magnetic_field

DELTA = 0.05  # Huber threshold on the unit-field residual (about 3°)
DT = 0.01  # s, the sample period of the problems
CONFIG = preset("scenarios", tau_acc=0.05, tau_mag=0.05)  # a strong pull: a 5 % correction per sample


def huber(r, delta=DELTA):
    """Σ huber(r_i): smooth (C¹), ½ r² for |r| ≤ δ, δ(|r| − ½δ) beyond."""
    a = ca.sqrt(r**2 + 1e-12)
    return ca.sum1(ca.if_else(a <= delta, 0.5 * r**2, delta * (a - 0.5 * delta)))


def robust_objective(x, xhat, y, p):
    """Eq. 19 with the magnetometer terms under a Huber loss instead of ½‖·‖²."""
    g0 = ca.norm_2(problem.gravity_vector(p))
    ms = problem.measurement_model(x, p)
    acc = 0.5 * problem.param(p, "acc_weight") * ca.sumsqr((ms[0:3] - y[0:3]) / g0)
    mag = problem.param(p, "mag_weight") * huber(ms[3:6] - y[3:6])
    head = problem.param(p, "head_weight") * huber(problem.heading_residual(x[0:4], xhat[0:4], y[3:6], p))
    prior = 0.5 * (ca.sumsqr(xhat[0:4] - x[0:4]) + problem.param(p, "accel_prior") * ca.sumsqr((xhat[4:7] - x[4:7]) / g0))
    return (acc + mag + head + prior) / problem.objective_scale(p)


def samples(count=20, seed=0):
    """(x̂, y, w): a prediction near the truth, the magnetometer bent by 25°; ``w`` the
    problem vector of eq. 19 the config gives at ``DT``."""
    rng = np.random.default_rng(seed)
    g, h = gravity("NED"), magnetic_field("NED", 60.0)
    p = np.array(nominal_problem_function()(DT, CONFIG.params(h))).ravel()
    out = []
    for _ in range(count):
        q = quat.normalize(rng.standard_normal(4))
        bent = quat.rotate_to_body(quat.product(q, quat.from_rotvec(np.radians(25) * quat.normalize(rng.standard_normal(3)))), h)
        y = np.concatenate([quat.rotate_to_body(q, -g) + 0.05 * rng.standard_normal(3), bent])
        xhat = np.concatenate([quat.product(q, quat.from_rotvec(0.02 * rng.standard_normal(3))), np.zeros(3)])
        out.append((q, xhat, y, p))
    return out


def main():
    reference, robust = problem.ipopt_solver(), problem.ipopt_solver(robust_objective)
    err = {"quadratic": [], "huber": []}
    for q, xhat, y, p in samples():
        for label, solver in (("quadratic", reference), ("huber", robust)):
            x = np.array(solver(x0=xhat, p=ca.vertcat(xhat, y, p), lbg=0, ubg=0)["x"]).ravel()
            assert solver.stats()["success"]
            err[label].append(float(np.degrees(quat.angle(quat.error(x[:4], q)))))
    for label, e in err.items():
        print(f"{label:<10} mean attitude error after one solve with a 25° magnetic disturbance: "
              f"{np.mean(e):.3f}°")
    return err


if __name__ == "__main__":
    main()
