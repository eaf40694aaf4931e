"""Learning from demonstrations: the GP of the proposed approach and the GMM of the baseline.

Each name is imported from its module when first used (:mod:`wam_mic._lazy`): the GP does not
load scikit-learn's GMM, nor the GMM the GP's compiled kernels.
"""

from typing import TYPE_CHECKING

from wam_mic._lazy import lazy_exports

if TYPE_CHECKING:
    from wam_mic.learning.gmm import Conditional, Conditioner, GaussianMixture
    from wam_mic.learning.gp import GaussianProcess, GPFitResult
    from wam_mic.learning.hyperparameters import GMMInit

_LAZY = {
    "Conditional": "wam_mic.learning.gmm",
    "Conditioner": "wam_mic.learning.gmm",
    "GMMInit": "wam_mic.learning.hyperparameters",
    "GaussianMixture": "wam_mic.learning.gmm",
    "GPFitResult": "wam_mic.learning.gp",
    "GaussianProcess": "wam_mic.learning.gp",
}

__all__ = [
    "Conditional",
    "Conditioner",
    "GMMInit",
    "GPFitResult",
    "GaussianMixture",
    "GaussianProcess",
]

__getattr__, __dir__ = lazy_exports(__name__, _LAZY)
