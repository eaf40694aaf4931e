"""wam_mic: uncertainty-aware minimal intervention control learned from demonstrations."""

from wam_mic.errors import InputError, NotFittedError, NotSPDError, WamMicError
from wam_mic.gains import (
    discrete_lqr_gains,
    finite_horizon_gains,
    lqr_gains,
    lqr_gains_diagonal,
    solve_lqr,
)
from wam_mic.policy import ImpedanceCommand

__all__ = [
    "ImpedanceCommand",
    "InputError",
    "NotFittedError",
    "NotSPDError",
    "WamMicError",
    "discrete_lqr_gains",
    "finite_horizon_gains",
    "lqr_gains",
    "lqr_gains_diagonal",
    "solve_lqr",
]
