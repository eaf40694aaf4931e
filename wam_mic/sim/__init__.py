"""Simulation: the paper's unit-mass end-effector, and the Barrett WAM in MuJoCo."""

from wam_mic.sim.log import TickLog
from wam_mic.sim.playback import ForcePulse, HandPlayback
from wam_mic.sim.pointmass import simulate_pointmass

__all__ = ["ForcePulse", "HandPlayback", "TickLog", "simulate_pointmass"]
