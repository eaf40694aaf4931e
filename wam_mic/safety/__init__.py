"""Safety between the policy and the controller: gain filtering and an energy tank."""

from wam_mic.safety.passivity import GainShaper, SafetyConfig

__all__ = ["GainShaper", "SafetyConfig"]
