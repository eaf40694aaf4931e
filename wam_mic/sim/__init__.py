"""Simulation: the paper's unit-mass end-effector, and the arms in MuJoCo.

``pointmass``, ``playback``, ``log`` and ``gl`` (which OpenGL backend renders) need neither
MuJoCo nor Pinocchio; ``scene`` (MuJoCo, dm_control.mjcf), ``loop`` (the physics loop) and
``teaching`` (recording demonstrations) do. Every name here is imported from its module on
first use (:mod:`wam_mic._lazy`), so a unit-mass run never loads MuJoCo, and
``from wam_mic.sim import gl`` loads nothing else.
"""

from typing import TYPE_CHECKING

from wam_mic._lazy import lazy_exports

if TYPE_CHECKING:
    from wam_mic.sim.log import TickLog
    from wam_mic.sim.loop import ArmRunConfig, simulate_arm
    from wam_mic.sim.playback import ForcePulse, HandPlayback
    from wam_mic.sim.pointmass import simulate_pointmass
    from wam_mic.sim.scene import Scene, SceneConfig, build_scene
    from wam_mic.sim.teaching import TeachingConfig, record_demonstration

_LAZY = {
    "TickLog": "wam_mic.sim.log",
    "ForcePulse": "wam_mic.sim.playback",
    "HandPlayback": "wam_mic.sim.playback",
    "simulate_pointmass": "wam_mic.sim.pointmass",
    "Scene": "wam_mic.sim.scene",
    "SceneConfig": "wam_mic.sim.scene",
    "build_scene": "wam_mic.sim.scene",
    "ArmRunConfig": "wam_mic.sim.loop",
    "simulate_arm": "wam_mic.sim.loop",
    "TeachingConfig": "wam_mic.sim.teaching",
    "record_demonstration": "wam_mic.sim.teaching",
}

__all__ = [
    "ArmRunConfig",
    "ForcePulse",
    "HandPlayback",
    "Scene",
    "SceneConfig",
    "TeachingConfig",
    "TickLog",
    "build_scene",
    "record_demonstration",
    "simulate_arm",
    "simulate_pointmass",
]

__getattr__, __dir__ = lazy_exports(__name__, _LAZY)
