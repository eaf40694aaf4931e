"""The learners' hyperparameters: the GP's defaults (the paper's, Sec. IV-A) and admissible
float64 bounds, and the GMM's EM seeding.

Plain data and checks, importing neither SciPy nor the compiled kernels: a scenario file is
read and validated against these without loading the learners (:mod:`wam_mic.learning.gp`,
:mod:`wam_mic.learning.gmm`, which take their defaults from here).
"""

from __future__ import annotations

import math
from enum import Enum
from typing import Literal

from wam_mic._validate import DBL_EPS, DBL_MAX, DBL_MIN, in_range, positive_scalar
from wam_mic.errors import InputError

Method = Literal["exact", "low_rank"]

LENGTH_SCALE = 0.1
"""Default kernel length scale ``l`` of Eq. (5), [m]: the paper's (Sec. IV-A)."""
SIGNAL_VARIANCE = 0.1
"""Default kernel variance ``epsilon_f^2`` of Eq. (5), the variance far from the data: the
paper's (Sec. IV-A)."""
NOISE_VARIANCE = 1e-3
"""Default observation noise variance ``epsilon_n^2``: the paper's (Sec. IV-A)."""
METHOD: Method = "exact"
"""Default conditioning: the exact GP of Eq. (6)-(7), the paper's."""

VARIANCE_FLOOR = 1e-12
"""The predictive variance is floored at ``VARIANCE_FLOOR * signal_variance`` against
round-off, so that its inverse (the policy's ``Q``, Eq. 9) stays finite."""

LENGTH_SCALE_RANGE = (math.sqrt(DBL_MIN), math.sqrt(DBL_MAX))
"""Admissible ``length_scale``, [input units]: 1.5e-154 to 1.3e154, where its square, by
which the kernel of Eq. (5) divides every squared distance, is a normal double. Below, the
square is subnormal (fewer digits) and, under 2.2e-162, 0: the kernel is 0 / 0 = NaN at zero
distance and the fit fails. Above, the square overflows (Python's ``**`` raises)."""

SIGNAL_VARIANCE_MIN = DBL_MIN / VARIANCE_FLOOR
"""Least ``signal_variance``, 2.2e-296: the floored variance ``VARIANCE_FLOOR *
signal_variance`` is then a normal double, so its inverse, the policy's ``Q`` of Eq. (9), is
finite (below, ``1 / variance`` overflows to inf and so do the gains)."""

NOISE_RELATIVE_MIN = DBL_EPS
"""Least ``noise_variance / signal_variance``, 2.2e-16: below, ``signal_variance +
noise_variance`` rounds to ``signal_variance``, the noise vanishes from the diagonal of the
training covariance, and that is the kernel matrix alone, singular to round-off for densely
sampled inputs. (Above the bound the Cholesky factorisation may still fail for data whose
kernel matrix is closer to singular than the noise:
:meth:`wam_mic.learning.gp.GaussianProcess.fit` then raises an
:class:`~wam_mic.errors.InputError` naming ``noise_variance``.)"""


def check_hyperparameters(length_scale: float, signal_variance: float, noise_variance: float):
    """Raise :class:`~wam_mic.errors.InputError` naming the field unless the kernel
    hyperparameters are positive, finite and within the float64 bounds :data:`LENGTH_SCALE_RANGE`,
    :data:`SIGNAL_VARIANCE_MIN` and :data:`NOISE_RELATIVE_MIN`; return them as floats."""
    length_scale = positive_scalar(length_scale, "length_scale")
    signal_variance = positive_scalar(signal_variance, "signal_variance")
    noise_variance = positive_scalar(noise_variance, "noise_variance")
    in_range(
        length_scale,
        "length_scale",
        *LENGTH_SCALE_RANGE,
        "where length_scale**2, the kernel's divisor, is a normal double",
    )
    in_range(
        signal_variance,
        "signal_variance",
        SIGNAL_VARIANCE_MIN,
        DBL_MAX,
        "where the floored variance 1e-12 signal_variance has a finite inverse",
    )
    noise_min = NOISE_RELATIVE_MIN * signal_variance
    if noise_variance < noise_min:
        raise InputError(
            f"noise_variance: {noise_variance!r} is below {noise_min:.3g}, 2.2e-16 "
            f"signal_variance, under which it vanishes beside signal_variance = "
            f"{signal_variance:g} on the diagonal of the training covariance"
        )
    if not math.isfinite(signal_variance + noise_variance):
        raise InputError(
            "noise_variance: signal_variance + noise_variance, the diagonal of the training "
            f"covariance, overflows ({signal_variance:g} + {noise_variance:g})"
        )
    return length_scale, signal_variance, noise_variance


class GMMInit(Enum):
    """How EM is started: a hard partition of the samples, turned into the initial weights,
    means and covariances by one M-step (:meth:`wam_mic.learning.gmm.GaussianMixture.initial`)."""

    KMEANS_PLUSPLUS = "kmeans++"
    """k-means clusters: scikit-learn's ``KMeans`` (one run of k-means++ seeding, then Lloyd
    iterations to convergence). The only initialisation that uses ``seed``."""
    TIME_BASED = "time_based"
    """Calinon's time-based seeding: each sequence of consecutive samples (see ``lengths``) is
    cut into ``n_components`` segments of equal duration, and segment ``k`` of every sequence
    seeds component ``k``. Deterministic (``seed`` is unused); suited to trajectories."""
