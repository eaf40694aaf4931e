"""Policies: demonstrations in, an :class:`ImpedanceCommand` per query out."""

from wam_mic.policy.command import ImpedanceCommand

__all__ = ["ImpedanceCommand"]
