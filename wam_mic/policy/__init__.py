"""Policies: demonstrations in, an :class:`ImpedanceCommand` per query out."""

from wam_mic.policy.command import ImpedanceCommand
from wam_mic.policy.gmr_mic import GMRParameters, GMRPolicy
from wam_mic.policy.uncertainty_aware import UncertaintyAwareParameters, UncertaintyAwarePolicy

__all__ = [
    "GMRParameters",
    "GMRPolicy",
    "ImpedanceCommand",
    "UncertaintyAwareParameters",
    "UncertaintyAwarePolicy",
]
