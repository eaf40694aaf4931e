"""Review a run: its Rerun recording, the paper's figures, an optional video.

Every name here is imported from its module on first use (:mod:`wam_mic._lazy`): the figures
load matplotlib, the recording and the viewers Rerun, and ``wam-mic view`` needs no
matplotlib.
"""

from typing import TYPE_CHECKING

from wam_mic._lazy import lazy_exports

if TYPE_CHECKING:
    from wam_mic.review.entities import STIFFNESS_SCALE, TIMELINE
    from wam_mic.review.figures import figures_for, make_figure, write_figures
    from wam_mic.review.recording import blueprint, log_run, logged_ticks, write_recording
    from wam_mic.review.video import Video, write_video
    from wam_mic.review.viewer import (
        Viewer,
        serve,
        spawn_viewer,
        stream,
        view,
        viewer_environment,
    )

_LAZY = {
    "STIFFNESS_SCALE": "wam_mic.review.entities",
    "TIMELINE": "wam_mic.review.entities",
    "figures_for": "wam_mic.review.figures",
    "make_figure": "wam_mic.review.figures",
    "write_figures": "wam_mic.review.figures",
    "blueprint": "wam_mic.review.recording",
    "log_run": "wam_mic.review.recording",
    "logged_ticks": "wam_mic.review.recording",
    "write_recording": "wam_mic.review.recording",
    "Video": "wam_mic.review.video",
    "write_video": "wam_mic.review.video",
    "Viewer": "wam_mic.review.viewer",
    "serve": "wam_mic.review.viewer",
    "spawn_viewer": "wam_mic.review.viewer",
    "stream": "wam_mic.review.viewer",
    "view": "wam_mic.review.viewer",
    "viewer_environment": "wam_mic.review.viewer",
}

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

__getattr__, __dir__ = lazy_exports(__name__, _LAZY)
