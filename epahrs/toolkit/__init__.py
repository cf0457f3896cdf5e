"""Your own estimator, declared once: state blocks, parameters, residual terms, losses.

>>> from epahrs.toolkit import Model, Huber, rotate_to_body, time_weight

:class:`Model` holds the declaration; from it come the IPOPT reference and the
Gauss-Newton solver (``epahrs.engines.ModelEstimator``), the C library with the API of the
built-in one (``epahrs generate --model FILE.py:NAME``) and the comparison of the
three (``epahrs compare --model ...``). ``docs/toolkit.md`` walks through an example.
The expression helpers below are those the built-in model is written with
(``time_weight(Δt, τ)``: its per-sample weight of a time constant).
"""

from ..symbolic.problem import closed_form_step
from ..symbolic.quaternion import conjugate, normalize, product, rotate_to_body, rotate_to_nav, rotate_unit_to_body
from ..symbolic.scalar import (MAX_STEPS_PER_TAU, clamp, inverse_norm, smax, smin, time_weight, unit_or_zero,
                              within_range)
from ..symbolic.spline import extrapolation_coefficients as spline_coefficients
from ..symbolic.spline import history_length
from .calibration import hard_iron, sphere_fit, sphere_spread
from .derive import ModelError
from .losses import Cauchy, Huber, Loss, Quadratic
from .model import Model, at_sample, decay, propagate

__all__ = ["MAX_STEPS_PER_TAU", "Cauchy", "Huber", "Loss", "Model", "ModelError", "Quadratic", "at_sample", "clamp", "closed_form_step", "conjugate",
           "decay", "hard_iron", "history_length", "inverse_norm", "normalize", "product", "propagate", "rotate_to_body",
           "rotate_to_nav", "rotate_unit_to_body", "smax", "smin", "sphere_fit", "sphere_spread", "spline_coefficients",
           "time_weight", "unit_or_zero", "within_range"]
