"""Simulation: the paper's unit-mass end-effector, and the Barrett WAM in MuJoCo.

``pointmass`` and ``playback`` need neither MuJoCo nor Pinocchio; ``scene`` (MuJoCo,
dm_control.mjcf) and ``wam`` (the physics loop, MuJoCo with the Pinocchio robot layer) do.
"""

from wam_mic.sim.log import TickLog
from wam_mic.sim.playback import ForcePulse, HandPlayback
from wam_mic.sim.pointmass import simulate_pointmass
from wam_mic.sim.scene import Scene, SceneConfig, build_scene
from wam_mic.sim.wam import WamRunConfig, simulate_wam

__all__ = [
    "ForcePulse",
    "HandPlayback",
    "Scene",
    "SceneConfig",
    "TickLog",
    "WamRunConfig",
    "build_scene",
    "simulate_pointmass",
    "simulate_wam",
]
