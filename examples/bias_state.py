"""A gyro bias in the state, ``x = [q, a, b]``, in place of the built-in observer.

``epahrs compare --model examples/bias_state.py:model``

The attitude prior is the kinematic step itself, from the previous estimate with the
bias being estimated, ``q⁻ ⊗ exp(½ (ω − b) Δt) − q``: so each sample's solve trades a
bias change against the other terms, and ``b`` follows what the accelerometer and the
magnetometer keep correcting. Its own prior is a random walk, ``b̂ = b⁻``, with a weight
that makes the bias integrate a persistent correction at any rate (``tau_bias``).
"""

import casadi as ca

from epahrs.toolkit import Model, decay, normalize, propagate, rotate_to_body, time_weight

model = Model("bias_state", doc="attitude, acceleration and gyro bias")
q = model.quaternion("q")
a = model.vector("a", 3, unit="m/s^2", doc="inertial acceleration in N")
b = model.vector("b", 3, unit="rad/s", doc="gyro bias")
tau_acc, tau_mag, accel_tau, p_a = (model.parameter(n) for n in ("tau_acc", "tau_mag", "accel_tau", "p_a"))
tau_bias = model.parameter("tau_bias", 1000.0, "s", lo=0, hi=ca.inf, lo_open=True,
                           doc="how slowly the bias follows a persistent attitude correction (inf: bias fixed)")

model.predict(q, propagate(q.prev, model.gyr - b.prev, model.dt))  # the gyro, less the bias
model.predict(a, decay(model.dt, accel_tau) * a.prev)

model.term("acc", (rotate_to_body(q.x, a.x - model.gravity) - model.acc) / model.g0,
           weight=time_weight(model.dt, tau_acc))
up_b = rotate_to_body(q.hat, model.up)
north_b = normalize(model.mag - ca.dot(model.mag, up_b) * up_b)
model.term("heading", ca.dot(rotate_to_body(q.x, model.east), north_b), weight=time_weight(model.dt, tau_mag))
model.term("q_prior", propagate(q.prev, model.gyr - b.x, model.dt) - q.x)  # the kinematics, with b free
model.term("a_prior", (a.hat - a.x) / model.g0, weight=p_a**2)
model.term("b_prior", b.hat - b.x, weight=0.25 * model.dt * tau_bias)  # a random walk
