"""Sensing: the hand tracker between the human and the policy."""

from wam_mic.sensing.tracker import Outlier, Tracker, Window

__all__ = ["Outlier", "Tracker", "Window"]
