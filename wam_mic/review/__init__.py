"""Review a run: its Rerun recording, the paper's figures, an optional video."""

from wam_mic.review.entities import STIFFNESS_SCALE, TIMELINE
from wam_mic.review.figures import figures_for, make_figure, write_figures
from wam_mic.review.recording import (
    blueprint,
    log_run,
    logged_ticks,
    write_recording,
)
from wam_mic.review.video import Video, write_video
from wam_mic.review.viewer import Viewer, serve, spawn_viewer, stream, view, viewer_environment

__all__ = [
    "STIFFNESS_SCALE",
    "TIMELINE",
    "Video",
    "Viewer",
    "blueprint",
    "figures_for",
    "log_run",
    "logged_ticks",
    "make_figure",
    "serve",
    "spawn_viewer",
    "stream",
    "view",
    "viewer_environment",
    "write_figures",
    "write_recording",
    "write_video",
]
