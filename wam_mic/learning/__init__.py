"""Learning from demonstrations: the GP of the proposed approach and the GMM of the baseline."""

from wam_mic.learning.gmm import Conditional, Conditioner, GaussianMixture, GMMInit
from wam_mic.learning.gp import GaussianProcess, GPFitResult

__all__ = [
    "Conditional",
    "Conditioner",
    "GMMInit",
    "GPFitResult",
    "GaussianMixture",
    "GaussianProcess",
]
