"""wam_mic: uncertainty-aware minimal intervention control learned from demonstrations.

The maths is importable without MuJoCo or Pinocchio: ``GaussianProcess``, the LQR gains, the
policies and their ``ImpedanceCommand``. The robot (``wam_mic.robot``, Pinocchio) and the
simulation (``wam_mic.sim``, MuJoCo) are imported from their packages.
"""

from wam_mic.errors import InputError, NotFittedError, NotSPDError, WamMicError
from wam_mic.gains import (
    lqr_gains,
    lqr_gains_diagonal,
    solve_lqr,
)
from wam_mic.learning import GaussianMixture, GaussianProcess, GMMInit
from wam_mic.policy import (
    GMRParameters,
    GMRPolicy,
    ImpedanceCommand,
    UncertaintyAwareParameters,
    UncertaintyAwarePolicy,
)

__all__ = [
    "GMMInit",
    "GMRParameters",
    "GMRPolicy",
    "GaussianMixture",
    "GaussianProcess",
    "ImpedanceCommand",
    "InputError",
    "NotFittedError",
    "NotSPDError",
    "UncertaintyAwareParameters",
    "UncertaintyAwarePolicy",
    "WamMicError",
    "lqr_gains",
    "lqr_gains_diagonal",
    "solve_lqr",
]
