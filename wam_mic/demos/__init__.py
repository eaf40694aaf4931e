"""Demonstrations: the file format, its loader, and generators of demonstrations."""

from wam_mic.demos.format import Demonstration, load_demonstration
from wam_mic.demos.synthetic import DEMONSTRATED_POINT, bag_carrying_demonstration

__all__ = [
    "DEMONSTRATED_POINT",
    "Demonstration",
    "bag_carrying_demonstration",
    "load_demonstration",
]
