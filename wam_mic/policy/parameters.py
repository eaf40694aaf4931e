"""The policies' hyperparameters: :class:`UncertaintyAwareParameters` (the proposed policy)
and :class:`GMRParameters` (the GMM/GMR baseline), with their defaults, the paper's
(Sec. IV-A, IV-D), and their checks.

Plain data, importing neither SciPy, scikit-learn nor the compiled kernels: a scenario's
``[policy]`` table is read into these without loading the policies
(:mod:`wam_mic.policy.uncertainty_aware`, :mod:`wam_mic.policy.gmr_mic`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from wam_mic._validate import DBL_MAX, DBL_MIN, positive_scalar
from wam_mic.errors import InputError
from wam_mic.learning.hyperparameters import (
    LENGTH_SCALE,
    METHOD,
    NOISE_VARIANCE,
    SIGNAL_VARIANCE,
    VARIANCE_FLOOR,
    GMMInit,
    Method,
    check_hyperparameters,
)

PriorMean = Literal["centroid", "zero", "constant"]

LAMBDA_R = 0.1
"""Default effort weight ``lambda_R`` of Eq. (11), [s^2]: the paper's (Sec. IV-A)."""
LAMBDA_E = 1e-4
"""Default energy regulariser ``lambda_E`` of Eq. (11), [m^2/s^2]: the paper's (Sec. IV-A)."""


def lambda_R_min(lambda_E: float, signal_variance: float) -> float:
    """The least ``lambda_R`` [s^2] whose gains are finite doubles wherever the GP predicts
    rest.

    The policy's squared stiffness per axis is ``k_P^2 = q / r = q E / lambda_R`` (Eq. 9,
    11 and the closed-form LQR), with ``q = 1 / variance`` at most ``1 / (VARIANCE_FLOOR
    signal_variance)`` (the GP's variance floor, reached where it is certain) and
    ``E = xd_des^2 + lambda_E``, ``lambda_E`` at rest. ``k_P^2`` there is at most
    ``DBL_MAX`` iff ``lambda_R >= lambda_E q_max / DBL_MAX``; below, the gains overflow to
    inf. (At a predicted speed the energy, hence the bound, is larger: the data decide it.)
    """
    q_max = 1.0 / (VARIANCE_FLOOR * signal_variance)
    return lambda_E * (q_max / DBL_MAX)


@dataclass(frozen=True)
class UncertaintyAwareParameters:
    """Hyperparameters of :class:`~wam_mic.policy.uncertainty_aware.UncertaintyAwarePolicy`;
    defaults are the paper's (Sec. IV-A)."""

    lambda_R: float = LAMBDA_R
    """Overall effort weight of Eq. (11), [s^2] (``R = lambda_R E^-1`` [s^4/m^2] with ``E``
    [m^2/s^2]); at least :func:`lambda_R_min`."""
    lambda_E: float = LAMBDA_E
    """Energy regulariser of Eq. (11), [m^2/s^2]: the energy assumed where no motion is
    predicted."""
    length_scale: float = LENGTH_SCALE
    """GP kernel length scale ``l`` of Eq. (5), [m] (of the input, the human hand position)."""
    signal_variance: float = SIGNAL_VARIANCE
    """GP kernel variance ``epsilon_f^2`` of Eq. (5): the variance far from the data."""
    noise_variance: float = NOISE_VARIANCE
    """GP observation noise ``epsilon_n^2``."""
    mean: PriorMean = "centroid"
    """GP prior mean, what ``x_des`` and ``xd_des`` return to far from the demonstrations:
    ``"centroid"`` (default) the mean demonstrated EE position and zero velocity, so an
    unsure robot drifts softly towards the middle of its demonstrated workspace and comes to
    rest; ``"zero"`` the paper's zero-mean GP (``x_des`` -> the task-frame origin, the
    shoulder, far away); ``"constant"`` the mean demonstrated position and velocity."""
    gp_method: Method = METHOD
    """How the GP is conditioned (:class:`~wam_mic.learning.GaussianProcess` ``method``):
    ``"exact"`` (default) the exact GP of Eq. (6)-(7), O(T^3) to fit and O(T^2) a query;
    ``"low_rank"`` its pivoted-Cholesky (Nyström) approximation, O(T m^2) to fit and O(m^2)
    a query, which keeps ``K_P`` and ``K_V`` within 1 % of the exact GP's at the
    demonstrated samples and the probe points and returns exactly the far-field prior
    (``benchmarks/speed.py`` measures both, ``docs/performance.md`` lists the figures)."""

    def __post_init__(self) -> None:
        """Check every field (:meth:`check_fields`) and ``lambda_R`` at least
        :func:`lambda_R_min` (:meth:`check_lambda_R`)."""
        self.check_fields()
        self.check_lambda_R()

    def check_fields(self) -> None:
        """Raise :class:`~wam_mic.errors.InputError` naming the field unless each field is in
        its own range: ``lambda_R``, ``lambda_E`` finite and > 0, the GP's hyperparameters
        within the float64 bounds of
        :func:`~wam_mic.learning.hyperparameters.check_hyperparameters`,
        ``mean`` and ``gp_method`` one of their choices."""
        positive_scalar(self.lambda_R, "lambda_R")
        positive_scalar(self.lambda_E, "lambda_E")
        check_hyperparameters(self.length_scale, self.signal_variance, self.noise_variance)
        if self.mean not in ("centroid", "zero", "constant"):
            raise InputError(f"mean: expected 'centroid', 'zero' or 'constant', got {self.mean!r}")
        if self.gp_method not in ("exact", "low_rank"):
            raise InputError(f"gp_method: expected 'exact' or 'low_rank', got {self.gp_method!r}")

    def check_lambda_R(self) -> None:
        """Raise :class:`~wam_mic.errors.InputError` naming ``lambda_R`` if it is below
        :func:`lambda_R_min` (the fields in range: :meth:`check_fields` first)."""
        lambda_R, lambda_E = float(self.lambda_R), float(self.lambda_E)
        signal_variance = float(self.signal_variance)
        least = lambda_R_min(lambda_E, signal_variance)
        if lambda_R < least:
            raise InputError(
                f"lambda_R: {lambda_R!r} is below {least:.3g} s^2, under which the stiffness "
                "where the GP predicts rest at its variance floor, sqrt(lambda_E / (1e-12 "
                f"signal_variance lambda_R)), overflows (lambda_E = {lambda_E:g}, "
                f"signal_variance = {signal_variance:g})"
            )


N_COMPONENTS = 4
"""Default number of GMM components: the paper's, for five demonstrations (Sec. IV-D)."""


@dataclass(frozen=True)
class GMRParameters:
    """Hyperparameters of :class:`~wam_mic.policy.gmr_mic.GMRPolicy`."""

    lambda_R: float = LAMBDA_R
    """Effort weight ``lambda_R`` of Eq. (11), [s^2], used only for the default ``R`` and for
    the reported ``energy``."""
    lambda_E: float = LAMBDA_E
    """Energy regulariser ``lambda_E`` of Eq. (11), [m^2/s^2], used only for the default
    ``R``."""
    reg_covar: float = 1e-6
    """Added to the diagonal of every GMM covariance (joint-space units squared: [m^2] for
    hand and EE positions, [m^2/s^2] for velocities). It bounds the conditional covariance
    ``Sigma`` from below by ``reg_covar I``, hence ``Q = Sigma^-1`` from above by
    ``I / reg_covar``."""
    tol: float = 1e-6
    """EM convergence threshold on the mean log-likelihood per sample, [nats]."""
    max_iter: int = 500
    """Maximum number of EM iterations."""
    init: GMMInit = GMMInit.TIME_BASED
    """EM seeding: by default each demonstration is cut into ``n_components`` phases of equal
    duration (Calinon's time-based initialisation); ``GMMInit.KMEANS_PLUSPLUS`` uses the
    seed."""

    def __post_init__(self) -> None:
        """Check every field. ``reg_covar`` is at least ``DBL_MIN`` (2.2e-308), so that
        ``Q``'s bound ``1 / reg_covar`` is finite; ``lambda_R`` is at least ``lambda_E /
        (reg_covar DBL_MAX)``, under which the default ``R``'s squared stiffness at rest,
        ``q / r <= lambda_E / (reg_covar lambda_R)``, can overflow."""
        for name in ("lambda_R", "lambda_E", "reg_covar", "tol"):
            positive_scalar(getattr(self, name), name)
        if self.reg_covar < DBL_MIN:
            raise InputError(
                f"reg_covar: {self.reg_covar!r} is below {DBL_MIN:.3g}, under which "
                "1 / reg_covar, the bound of Q, overflows"
            )
        least = self.lambda_E * ((1.0 / self.reg_covar) / DBL_MAX)
        if self.lambda_R < least:
            raise InputError(
                f"lambda_R: {self.lambda_R!r} is below {least:.3g} s^2, under which the "
                "stiffness at rest, sqrt(lambda_E / (reg_covar lambda_R)), can overflow "
                f"(lambda_E = {self.lambda_E:g}, reg_covar = {self.reg_covar:g})"
            )
        if not isinstance(self.max_iter, int) or self.max_iter < 1:
            raise InputError(f"max_iter: expected an integer >= 1, got {self.max_iter!r}")
        if not isinstance(self.init, GMMInit):
            raise InputError(f"init: expected a GMMInit, got {self.init!r}")
