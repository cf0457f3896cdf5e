"""The built-in model's per-sample problem with a Huber loss on the accelerometer term.

One command runs it through IPOPT, the Gauss-Newton solver and the generated C:
``epahrs compare --model examples/huber_accelerometer.py:model``.

With least squares the accelerometer's pull grows with its residual, so a large
translational acceleration tilts the estimate; with Huber it stops growing beyond
``huber_acc`` (a fraction of g) and the attitude prior keeps the rest.
"""

import casadi as ca

from epahrs.toolkit import Huber, Model, decay, normalize, rotate_to_body, time_weight

model = Model("huber_accelerometer", doc="attitude and acceleration, Huber loss on the accelerometer")
q = model.quaternion("q")  # predicted by the gyro
a = model.vector("a", 3, unit="m/s^2", doc="inertial acceleration in N")
tau_acc, tau_mag, accel_tau, p_a = (model.parameter(n) for n in ("tau_acc", "tau_mag", "accel_tau", "p_a"))
delta = model.parameter("huber_acc", 0.05, lo=0, hi=ca.inf, lo_open=True, hi_open=True,
                        doc="Huber threshold of the accelerometer residual, a fraction of g")
model.predict(a, decay(model.dt, accel_tau) * a.prev)  # held, and decayed with accel_tau

# The terms of eq. 19: each a residual, its weight (a time constant at this dt) and its loss.
model.term("acc", (rotate_to_body(q.x, a.x - model.gravity) - model.acc) / model.g0,
           weight=time_weight(model.dt, tau_acc), loss=Huber(delta))
up_b = rotate_to_body(q.hat, model.up)  # the predicted up, in the body frame
north_b = normalize(model.mag - ca.dot(model.mag, up_b) * up_b)  # the measured north, made horizontal
model.term("heading", ca.dot(rotate_to_body(q.x, model.east), north_b), weight=time_weight(model.dt, tau_mag))
model.term("q_prior", q.hat - q.x)
model.term("a_prior", (a.hat - a.x) / model.g0, weight=p_a**2)
