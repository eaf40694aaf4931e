"""Review a run: its Rerun recording, the paper's figures, an optional video."""

from wam_mic.review.recording import (
    STIFFNESS_SCALE,
    TIMELINE,
    blueprint,
    log_run,
    logged_ticks,
    write_recording,
)
from wam_mic.review.viewer import Viewer, serve, spawn_viewer, stream, view, viewer_environment

__all__ = [
    "STIFFNESS_SCALE",
    "TIMELINE",
    "Viewer",
    "blueprint",
    "log_run",
    "logged_ticks",
    "serve",
    "spawn_viewer",
    "stream",
    "view",
    "viewer_environment",
    "write_recording",
]
