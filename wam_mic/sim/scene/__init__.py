"""The bag-carrying scene: an arm (the WAM by default) on a pedestal, a table, a two-handled
bag and the human.

Rooms: ``config`` (:class:`SceneConfig`, what is built), ``arm`` (the arm's MuJoCo model
from its description), ``build`` (:func:`build_scene` and the :class:`Scene` handle the loop
uses), ``props`` (floor, lights, cameras, pedestal, table, bag, the human's hand),
``human`` (the rest of the human, visual only, posed on replay) and ``asset_cache``
(MuJoCo's process-wide cache of compiled meshes, which a one-scene process turns off:
:func:`disable_asset_cache`).
"""

import os
from typing import TYPE_CHECKING

from wam_mic._lazy import lazy_exports
from wam_mic.sim import gl

# dm_control picks its OpenGL backend once, at import, and warns when GLFW finds no display:
# choose EGL where it is the backend that works before build imports dm_control.
if "MUJOCO_GL" not in os.environ and gl.use_egl():
    os.environ["MUJOCO_GL"] = "egl"

from wam_mic.sim.scene.config import SceneConfig

if TYPE_CHECKING:
    from wam_mic.sim.scene.arm import arm_element
    from wam_mic.sim.scene.asset_cache import (
        asset_cache_off,
        disable_asset_cache,
        set_asset_cache_capacity,
    )
    from wam_mic.sim.scene.build import Scene, build_scene
    from wam_mic.sim.scene.human import human_description_dir
    from wam_mic.sim.scene.props import BAG, HAND, TABLE_TOP

_LAZY = {
    "asset_cache_off": "wam_mic.sim.scene.asset_cache",
    "disable_asset_cache": "wam_mic.sim.scene.asset_cache",
    "set_asset_cache_capacity": "wam_mic.sim.scene.asset_cache",
    "Scene": "wam_mic.sim.scene.build",
    "arm_element": "wam_mic.sim.scene.arm",
    "build_scene": "wam_mic.sim.scene.build",
    "human_description_dir": "wam_mic.sim.scene.human",
    "BAG": "wam_mic.sim.scene.props",
    "HAND": "wam_mic.sim.scene.props",
    "TABLE_TOP": "wam_mic.sim.scene.props",
}
"""The names whose modules import MuJoCo or dm_control, each imported on first use (PEP 562),
so that :class:`SceneConfig` (plain data, which the scenario's ``[plant]`` reads its defaults
from) loads without them."""


__all__ = [
    "BAG",
    "HAND",
    "TABLE_TOP",
    "Scene",
    "SceneConfig",
    "arm_element",
    "asset_cache_off",
    "build_scene",
    "disable_asset_cache",
    "human_description_dir",
    "set_asset_cache_capacity",
]

__getattr__, __dir__ = lazy_exports(__name__, _LAZY)
