"""epahrs: the estimation-prediction AHRS of Salmerón-Quiroz et al. (IJMEM 2015)
as an optimisation problem in CasADi, IPOPT as reference, exported to C."""

from .config import DEFAULT, PAPER, SCENARIOS, Config, preset
from .engines.builtin import Estimator

__all__ = ["Config", "DEFAULT", "PAPER", "SCENARIOS", "Estimator", "preset"]
__version__ = "0.1.0"
