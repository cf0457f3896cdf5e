"""The built-in estimator extended: a magnetometer offset (hard iron) as a state.

``epahrs bench --data ../shared/data/broad --estimators epahrs --model examples/default_with_mag_offset.py:model``

A user's model that starts from the built-in one (``epahrs.models.default.make``)
keeps everything around its solve: the bias observer, rest detection, the start-up
ramp, the accelerometer low-passed in N, the disturbance gates. This one adds a block,
the offset ``o`` of the magnetometer in its own units, and one term: the reading less
the offset against the reference field at the first sample's norm, weighed by a time
constant and off while the field is implausible. Its prior is a random walk. The
heading term still reads the raw reading: this example shows how to extend the model;
online calibration that corrects the heading is a later step (DESIGN §13).
"""

import math

from epahrs.models.default import make
from epahrs.toolkit import rotate_to_body, time_weight

model, parts = make("mag_offset")
tau_offset = model.parameter("tau_offset", 60.0, "s", lo=0, hi=math.inf, lo_open=True,
                             doc="time constant of the offset's correction by the full field")
o = model.vector("o", 3, unit="magnetometer units", doc="hard-iron offset of the magnetometer")
norm = parts.mag_norm.now  # the reference field's norm: the first sample's
model.term("offset", (model.mag - o.x) / norm - rotate_to_body(parts.q.x, model.field),
           weight=time_weight(model.dt, tau_offset), gate=parts.field_ok)
model.term("offset_prior", (o.hat - o.x) / norm)
