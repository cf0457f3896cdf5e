"""The estimation-prediction AHRS in Python: the built-in model's estimator (paper §3-4).

>>> from epahrs import Estimator
>>> est = Estimator("default")                                # doctest: +SKIP
>>> est.init(acc=acc0, mag=mag0)                              # doctest: +SKIP
>>> q = est.update(gyr, acc, mag, dt)[0:4]                    # doctest: +SKIP

The built-in estimator is the model file ``epahrs/models/default.py``; this is its
:class:`~epahrs.engines.ModelEstimator` (one update for every model, DESIGN §12), made
from a :class:`~epahrs.config.Config` or a preset name (the ``paper`` preset: its
``paper_model``, the acceleration jointly with the tilt). ``solver="embedded"`` runs the
solver of the generated C (Gauss-Newton on the manifold until its estimated error is
below ``solve_tol``); ``solver="ipopt"`` solves eq. 19 with IPOPT at every sample (the
reference).
"""

from __future__ import annotations

from ..checks import check_vector
from ..config import Config, PRESETS, preset
from ..models.default import model_of, params_of
from ..symbolic import initial
from ..toolkit.calibration import STATES
from .estimator import ModelEstimator


class Estimator(ModelEstimator):
    """The built-in estimator, or ``model``'s.

    Args:
        config: a :class:`Config` or a preset name (``"default"``, ``"scenarios"``,
            ``"paper"``); with ``model``, a preset name of that model.
        solver: ``"embedded"`` (the solver of the C code) or ``"ipopt"`` (reference).
        model: an ``epahrs.toolkit.Model`` of your own instead of the built-in one.
        params: ``{name: value}`` over the config's (or the model preset's) parameters.
        check_embedded: see :class:`~epahrs.engines.ModelEstimator`.
    """

    def __init__(self, config="default", solver="embedded", model=None, params=None, check_embedded=False):
        if model is None:
            if isinstance(config, str):
                config = preset(config)
            if not isinstance(config, Config):
                raise ValueError(f"config must be a Config or one of {sorted(PRESETS)}, got {config!r}")
            self.config = config
            model, base = model_of(config), params_of(config)
        else:
            if config != "default" and config not in model.presets:
                raise ValueError(f"model {model.name!r} has no preset {config!r}: "
                                 f"{sorted(['default', *model.presets])}")
            self.config, base = None, dict(model.presets.get(config, {}))
        super().__init__(model, solver, {**base, **(params or {})}, check_embedded)

    def init(self, acc=None, mag=None, x=None, h=None, q=None):
        """As :meth:`ModelEstimator.init`. The built-in with ``Config.mag_dip_deg`` set
        starts from ``acc`` and ``mag`` (TRIAD) in the field of that dip."""
        dip = None if self.config is None else self.config.mag_dip_deg
        if dip is not None and q is None and x is None and h is None and acc is not None and mag is not None:
            h = self.config.field(dip)
            q = initial.triad(check_vector(acc, "acc", nonzero=True), check_vector(mag, "mag", nonzero=True), h,
                              self.config.up())
        return super().init(acc=acc, mag=mag, x=x, h=h, q=q)

    @property
    def acceleration(self):
        """The inertial acceleration in N, m/s² (block ``acceleration``): the
        accelerometer less gravity at the predicted attitude, or with ``joint_accel``
        (the paper) eq. 19's joint estimate."""
        return self.block("acceleration")

    @property
    def linear_acceleration(self):
        """The inertial acceleration in the body frame, ``C(q) a``, m/s² (output ``linear``)."""
        return self.output("linear")

    @property
    def gravity(self):
        """Gravity as the accelerometer senses it, in the body frame, ``−C(q) g``, m/s²
        (output ``gravity``)."""
        return self.output("gravity")

    @property
    def bias(self):
        """The gyro bias estimate, rad/s (signal ``bias``)."""
        return self.signal("bias")

    @property
    def mag_offset(self):
        """The magnetometer's hard-iron offset in use, body frame, in the magnetometer's
        unit (signal ``mag_offset``: the online calibration, zero until the sensor has
        turned enough, and with ``mag_cal`` off)."""
        return self.signal("mag_offset")

    @property
    def mag_cal_state(self):
        """What the magnetometer's online calibration decided at the last update, by name
        (``toolkit.calibration.STATES``: ``off``, ``fitting``, ``accepted``, ``rejected``
        as a disturbance, ``reverted`` to the offset before; signal ``mag_cal_state``)."""
        return STATES[int(self.signal("mag_cal_state")[0])]

    @property
    def reference_field(self):
        """The unit reference magnetic field ``h`` in N in use."""
        return self.h.copy()
