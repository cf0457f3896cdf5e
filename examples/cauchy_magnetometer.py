"""The whole magnetometer vector with a Cauchy loss, and a gated accelerometer.

``epahrs compare --model examples/cauchy_magnetometer.py:model``

What the built-in model cannot do: its magnetometer terms are least squares, switched
off by a yes/no disturbance check. Here the full field direction corrects heading and
tilt, and a disturbed reading loses its pull smoothly: Cauchy's weight
``1/(1 + |r|²/δ²)`` is ½ at ``|r| = δ`` and near zero far beyond. The accelerometer term
is gated: left out of a sample whose norm is more than ``acc_gate`` from g.
"""

import casadi as ca

from epahrs.toolkit import Cauchy, Model, decay, normalize, rotate_to_body, time_weight

model = Model("cauchy_magnetometer", doc="attitude and acceleration, Cauchy loss on the magnetometer")
q = model.quaternion("q")
a = model.vector("a", 3, unit="m/s^2", doc="inertial acceleration in N")
tau_acc, tau_mag, accel_tau, p_a = (model.parameter(n) for n in ("tau_acc", "tau_mag", "accel_tau", "p_a"))
delta = model.parameter("cauchy_mag", 0.3, lo=0, hi=ca.inf, lo_open=True, hi_open=True,
                        doc="Cauchy scale of the unit magnetometer residual")
acc_gate = model.parameter("acc_gate", 1.0, lo=0, hi=ca.inf, lo_open=True,
                           doc="accelerometer left out when its norm is more than this fraction of g from g")
model.predict(a, decay(model.dt, accel_tau) * a.prev)

model.term("acc", (rotate_to_body(q.x, a.x - model.gravity) - model.acc) / model.g0,
           weight=time_weight(model.dt, tau_acc),
           gate=ca.fabs(ca.norm_2(model.acc) - model.g0) < acc_gate * model.g0)
up_b = rotate_to_body(q.hat, model.up)  # the predicted up, in the body frame
north_b = normalize(model.mag - ca.dot(model.mag, up_b) * up_b)  # the measured north, made horizontal
model.term("heading", ca.dot(rotate_to_body(q.x, model.east), north_b), weight=time_weight(model.dt, tau_mag),
           loss=Cauchy(delta))
model.term("q_prior", q.hat - q.x)
model.term("a_prior", (a.hat - a.x) / model.g0, weight=p_a**2)
