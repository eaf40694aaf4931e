"""Which OpenGL backend MuJoCo renders with: EGL where no display is reachable."""

from __future__ import annotations

import os
import sys


def use_egl() -> bool:
    """Whether to render with EGL: ``MUJOCO_GL=egl``, or Linux with neither ``DISPLAY`` nor
    ``WAYLAND_DISPLAY`` set (a headless machine, where GLFW, MuJoCo's default, cannot open a
    context)."""
    if os.environ.get("MUJOCO_GL", "").lower() == "egl":
        return True
    return sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    )
