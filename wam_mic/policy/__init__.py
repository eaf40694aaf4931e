"""Policies: demonstrations in, an :class:`ImpedanceCommand` per query out.

Each name is imported from its module when first used (:mod:`wam_mic._lazy`): the command and
the :class:`Policy` protocol need neither the GP nor the GMM.
"""

from typing import TYPE_CHECKING

from wam_mic._lazy import lazy_exports

if TYPE_CHECKING:
    from wam_mic.policy.command import FIELD_NAMES, ImpedanceCommand
    from wam_mic.policy.gmr_mic import GMRPolicy
    from wam_mic.policy.parameters import GMRParameters, UncertaintyAwareParameters
    from wam_mic.policy.protocol import Policy
    from wam_mic.policy.uncertainty_aware import UncertaintyAwarePolicy

_LAZY = {
    "FIELD_NAMES": "wam_mic.policy.command",
    "ImpedanceCommand": "wam_mic.policy.command",
    "GMRParameters": "wam_mic.policy.parameters",
    "GMRPolicy": "wam_mic.policy.gmr_mic",
    "Policy": "wam_mic.policy.protocol",
    "UncertaintyAwareParameters": "wam_mic.policy.parameters",
    "UncertaintyAwarePolicy": "wam_mic.policy.uncertainty_aware",
}

__all__ = [
    "FIELD_NAMES",
    "GMRParameters",
    "GMRPolicy",
    "ImpedanceCommand",
    "Policy",
    "UncertaintyAwareParameters",
    "UncertaintyAwarePolicy",
]

__getattr__, __dir__ = lazy_exports(__name__, _LAZY)
