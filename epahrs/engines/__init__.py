"""What runs a model: the Python estimator (Gauss-Newton or IPOPT at every sample), the
generated C through ctypes, the batch entry over a log, and the smoother.

>>> from epahrs.engines import CModel, ModelEstimator
"""

from .builtin import Estimator
from .clib import CModel
from .estimator import ModelEstimator

__all__ = ["CModel", "Estimator", "ModelEstimator"]
