"""Review a run: its Rerun recording, the paper's figures, an optional video."""

from wam_mic.review.recording import TIMELINE, blueprint, log_run, logged_ticks, write_recording

__all__ = ["TIMELINE", "blueprint", "log_run", "logged_ticks", "write_recording"]
