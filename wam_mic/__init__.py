"""wam_mic: uncertainty-aware minimal intervention control learned from demonstrations.

The maths is importable without MuJoCo or Pinocchio: ``GaussianProcess``, the LQR gains, the
policies and their ``ImpedanceCommand``. The robot (``wam_mic.robot``, Pinocchio) and the
simulation (``wam_mic.sim``, MuJoCo) are imported from their packages.

``import wam_mic`` loads only the error types; each other name here is imported from its
module when first used (PEP 562), so that a process that needs one command, or none of the
maths, does not load NumPy's compiled kernels, SciPy and numba for it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from wam_mic._lazy import lazy_exports
from wam_mic.errors import InputError, NotFittedError, NotSPDError, WamMicError

if TYPE_CHECKING:
    from wam_mic.gains import lqr_gains, lqr_gains_diagonal, solve_lqr
    from wam_mic.learning import GaussianMixture, GaussianProcess, GMMInit
    from wam_mic.policy import (
        GMRParameters,
        GMRPolicy,
        ImpedanceCommand,
        UncertaintyAwareParameters,
        UncertaintyAwarePolicy,
    )

_LAZY = {
    "lqr_gains": "wam_mic.gains",
    "lqr_gains_diagonal": "wam_mic.gains",
    "solve_lqr": "wam_mic.gains",
    "GaussianMixture": "wam_mic.learning",
    "GaussianProcess": "wam_mic.learning",
    "GMMInit": "wam_mic.learning",
    "GMRParameters": "wam_mic.policy",
    "GMRPolicy": "wam_mic.policy",
    "ImpedanceCommand": "wam_mic.policy",
    "UncertaintyAwareParameters": "wam_mic.policy",
    "UncertaintyAwarePolicy": "wam_mic.policy",
}
"""Each public name that is imported when first used, and the package it comes from."""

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


__getattr__, __dir__ = lazy_exports(__name__, _LAZY)
