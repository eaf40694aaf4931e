"""Gaussian Process regression with the squared-exponential kernel of Eq. (5): exact or low-rank.

Two ways to condition the GP on T training samples (``GaussianProcess(method=...)``):

- ``"exact"`` (default): Eq. (6)-(7) through the Cholesky factor of the (T, T) training
  covariance, equal to scikit-learn's ``GaussianProcessRegressor`` to round-off. The fit
  grows as T^3 in time and T^2 in memory, a query as T^2 (the variance's triangular solve),
  so the exact GP stops fitting in a 1 kHz tick at about a thousand samples, and fitting at
  all at a few ten thousand.
- ``"low_rank"``: the Nyström factor of a pivoted Cholesky of the training kernel and the
  posterior of the deterministic training conditional (:mod:`wam_mic.learning.low_rank`).
  Densely sampled demonstrations are redundant: the factor keeps m inducing inputs, a subset
  of the training inputs, where m grows with the length of distinct path the hand sweeps,
  not with T: 6 to 15 per length scale of path at the default tolerance, m = 153 for
  T = 801 and 319 for T = 4005 (five overlapping demonstrations). The fit grows as T m^2 in
  time and T m in memory, a query as m^2, so it fits in a 1 kHz tick up to about a thousand
  inducing inputs. Far from the data (no training input within 6 length scales) it returns
  exactly the prior mean and ``signal_variance``. It keeps the policy's ``K_P`` and ``K_V``
  within 1 % relative of the exact GP's at every demonstrated sample and at p1-p3
  (tests/test_gp_scale.py asserts that bound, on the transport data and on random curves).

``docs/performance.md`` lists the measured times and sizes; ``benchmarks/speed.py`` measures
them again.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal, cast

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike
from scipy.spatial.distance import cdist

from wam_mic._validate import finite_array, positive_scalar
from wam_mic.errors import InputError, NotFittedError
from wam_mic.learning.hyperparameters import (
    LENGTH_SCALE,
    METHOD,
    NOISE_VARIANCE,
    SIGNAL_VARIANCE,
    VARIANCE_FLOOR,
    Method,
    check_hyperparameters,
)
from wam_mic.learning.low_rank import LowRankPosterior

if TYPE_CHECKING:
    import scipy.optimize

MeanKind = Literal["zero", "constant"]
# Bounds of the hyperparameter search, in the hyperparameters' own units (within the
# admissible bounds of wam_mic.learning.hyperparameters).
_BOUNDS = {
    "length_scale": (1e-4, 1e3),
    "signal_variance": (1e-8, 1e4),
    "noise_variance": (1e-10, 1e2),
}


@dataclass(frozen=True)
class GPFitResult:
    """What :meth:`GaussianProcess.fit` did."""

    length_scale: float
    """Kernel length scale ``l`` used for prediction, [input units]."""
    signal_variance: float
    """Kernel output variance ``epsilon_f^2``, [output units^2]."""
    noise_variance: float
    """Observation noise ``epsilon_n^2`` on the diagonal, [output units^2]."""
    log_marginal_likelihood: float
    """``log p(Y | X)`` summed over the outputs, at the hyperparameters above."""
    optimized: bool
    """Whether the hyperparameters were learned by maximising the log marginal likelihood."""
    success: bool = True
    """For an optimised fit, whether the optimiser reported convergence."""
    message: str = ""
    """For an optimised fit, the optimiser's message."""


class GaussianProcess:
    """GP regression with the paper's squared-exponential kernel, one kernel for all outputs.

    The kernel of Eq. (5) is ``k(a, b) = signal_variance * exp(-|a - b|^2 / length_scale^2)``
    (no factor 1/2: scikit-learn's ``RBF`` length scale equals ``length_scale / sqrt(2)``),
    with ``noise_variance`` added on the diagonal of the training covariance. Each output
    dimension is an independent GP sharing that kernel, so the predictive covariance is the
    diagonal of Eq. (8) and its variance, Eq. (7), is the same for every output.

    The prior mean decides what the GP predicts far from the data, where the kernel vanishes
    and the mean of Eq. (6) returns to ``m``:

    - ``"zero"``: ``m = 0``, as in Eq. (6) with a zero mean function. For a desired position
      this pulls the target towards the origin of the task frame far from the data.
    - ``"constant"``: ``m`` = the mean of the training outputs, per output.
    - an array of shape ``(D_out,)``: a fixed prior mean chosen by the caller.

    The predictive variance far from the data tends to ``signal_variance`` whatever the mean.

    Args:
        length_scale: ``l`` > 0, [input units], within
            :data:`~wam_mic.learning.hyperparameters.LENGTH_SCALE_RANGE`.
        signal_variance: ``epsilon_f^2`` > 0, [output units^2], at least
            :data:`~wam_mic.learning.hyperparameters.SIGNAL_VARIANCE_MIN`.
        noise_variance: ``epsilon_n^2`` > 0, [output units^2], at least
            :data:`~wam_mic.learning.hyperparameters.NOISE_RELATIVE_MIN` ``* signal_variance``.
        mean: ``"zero"``, ``"constant"`` or a fixed prior mean of shape (D_out,).
        method: ``"exact"`` or ``"low_rank"`` (see the module docstring).
        low_rank_tolerance: ``"low_rank"`` only: the largest residual variance of the
            Nyström factor at a training input, relative to ``signal_variance``, in (0, 1).
    """

    def __init__(
        self,
        length_scale: float = LENGTH_SCALE,
        signal_variance: float = SIGNAL_VARIANCE,
        noise_variance: float = NOISE_VARIANCE,
        mean: MeanKind | np.ndarray = "zero",
        method: Method = METHOD,
        low_rank_tolerance: float = 1e-12,
    ) -> None:
        self.length_scale, self.signal_variance, self.noise_variance = check_hyperparameters(
            length_scale, signal_variance, noise_variance
        )
        if isinstance(mean, str):
            if mean not in ("zero", "constant"):
                raise InputError(f"mean: expected 'zero', 'constant' or an array, got {mean!r}")
            self.mean: MeanKind | np.ndarray = mean
        else:
            self.mean = finite_array(mean, "mean", ndim=1)
        if method not in ("exact", "low_rank"):
            raise InputError(f"method: expected 'exact' or 'low_rank', got {method!r}")
        self.method: Method = method
        self.low_rank_tolerance = positive_scalar(low_rank_tolerance, "low_rank_tolerance")
        if self.low_rank_tolerance >= 1.0:
            raise InputError(f"low_rank_tolerance: must be < 1, got {low_rank_tolerance!r}")
        self._X: np.ndarray | None = None
        self._low_rank: LowRankPosterior | None = None

    # -- kernel -------------------------------------------------------------------------------

    def kernel(self, A, B) -> np.ndarray:
        """Kernel matrix ``k(A_i, B_j)``, shape (N, M), for inputs A (N, D_in) and B (M, D_in)."""
        return self._kernel(
            np.atleast_2d(A), np.atleast_2d(B), self.length_scale, self.signal_variance
        )

    @staticmethod
    def _kernel(A: np.ndarray, B: np.ndarray, length_scale: float, signal_variance: float):
        # A squared distance / length_scale**2 past DBL_MAX is inf, and exp(-inf) = 0 the
        # kernel's value (below DBL_MIN anyway): not worth a warning.
        with np.errstate(over="ignore"):
            return signal_variance * np.exp(-cdist(A, B, "sqeuclidean") / length_scale**2)

    # -- fitting ------------------------------------------------------------------------------

    def fit(self, X: ArrayLike, Y: ArrayLike, *, optimize: bool = False) -> GPFitResult:
        """Condition the GP on training data.

        Args:
            X: training inputs, shape (T, D_in), T >= 2.
            Y: training outputs, shape (T, D_out) (or (T,) for one output).
            optimize: learn ``length_scale``, ``signal_variance`` and ``noise_variance`` by
                maximising the log marginal likelihood (L-BFGS-B on their logarithms, with the
                analytic gradient, started from the current values), and keep the result.
                The search uses the exact likelihood, at O(T^3) per step, whatever the method.

        Returns:
            The hyperparameters in use and the log marginal likelihood there (for
            ``"low_rank"``, that of the low-rank model).
        """
        X = finite_array(X, "X", ndim=2)
        Y = finite_array(Y, "Y", ndim=(1, 2))
        self._single_output = Y.ndim == 1
        if X.shape[0] != Y.shape[0]:
            raise InputError(f"X, Y: lengths differ ({X.shape[0]} inputs, {Y.shape[0]} outputs)")
        if X.shape[0] < 2:  # before the reshape, which cannot infer a width from no rows
            raise InputError(f"X: need at least 2 samples, got {X.shape[0]}")
        Y = Y.reshape(len(Y), -1)
        if isinstance(self.mean, np.ndarray):
            if self.mean.shape != (Y.shape[1],):
                raise InputError(f"mean: expected shape ({Y.shape[1]},), got {self.mean.shape}")
            prior_mean = self.mean
        elif self.mean == "constant":
            prior_mean = Y.mean(axis=0)
        else:
            prior_mean = np.zeros(Y.shape[1])
        residual = Y - prior_mean

        result = None
        if optimize:
            result = self._optimize(X, residual)
            self.length_scale, self.signal_variance, self.noise_variance = (
                float(v) for v in np.exp(result.x)
            )
        try:
            if self.method == "low_rank":
                self._low_rank = LowRankPosterior.fit(
                    X,
                    residual,
                    self.length_scale,
                    self.signal_variance,
                    self.noise_variance,
                    self.low_rank_tolerance,
                )
                self._L = self._alpha = None
                lml = self._low_rank.log_marginal_likelihood
            else:
                K = self._kernel(X, X, self.length_scale, self.signal_variance)
                K[np.diag_indices_from(K)] += self.noise_variance
                self._L = scipy.linalg.cholesky(K, lower=True)
                self._alpha = scipy.linalg.cho_solve((self._L, True), residual)
                self._low_rank = None
                lml = self._lml_from_factor(self._L, residual, self._alpha)
        except np.linalg.LinAlgError:
            raise InputError(
                f"noise_variance: the training covariance of {len(X)} samples plus "
                f"noise_variance = {self.noise_variance:g} on its diagonal is not positive "
                f"definite in float64 (signal_variance {self.signal_variance:g}, length_scale "
                f"{self.length_scale:g}); a larger noise_variance makes it so"
            ) from None
        except MemoryError:
            T = len(X)
            what = (
                f"its ({T}, {T}) covariance takes {8 * T * T / 1e9:.3g} GB"
                if self.method == "exact"
                else "its low-rank factor does not fit in memory"
            )
            raise InputError(
                f"method: the {self.method} GP of {T} training samples: {what}; "
                "fewer samples (or method 'low_rank') fit"
            ) from None
        self._X, self._prior_mean, self._residual = X, prior_mean, residual
        return GPFitResult(
            length_scale=self.length_scale,
            signal_variance=self.signal_variance,
            noise_variance=self.noise_variance,
            log_marginal_likelihood=lml,
            optimized=optimize,
            success=True if result is None else bool(result.success),
            message="" if result is None else str(result.message),
        )

    @staticmethod
    def _lml_from_factor(L: np.ndarray, residual: np.ndarray, alpha: np.ndarray) -> float:
        T, D_out = residual.shape
        return float(
            -0.5 * np.sum(residual * alpha)
            - D_out * np.sum(np.log(np.diag(L)))
            - 0.5 * D_out * T * np.log(2.0 * np.pi)
        )

    def _neg_lml_and_grad(self, log_theta: np.ndarray, X: np.ndarray, residual: np.ndarray):
        length_scale, signal_variance, noise_variance = np.exp(log_theta)
        sq_dist = cdist(X, X, "sqeuclidean")
        K_f = signal_variance * np.exp(-sq_dist / length_scale**2)
        K = K_f.copy()
        K[np.diag_indices_from(K)] += noise_variance
        try:
            L = scipy.linalg.cholesky(K, lower=True)
        except np.linalg.LinAlgError:
            return np.inf, np.zeros(3)
        alpha = scipy.linalg.cho_solve((L, True), residual)
        lml = self._lml_from_factor(L, residual, alpha)
        # d lml / d theta = 1/2 tr((alpha alpha' - D_out K^-1) dK/dtheta), theta in log space.
        K_inv = scipy.linalg.cho_solve((L, True), np.eye(len(K)))
        W = alpha @ alpha.T - residual.shape[1] * K_inv
        dK = (
            K_f * (2.0 * sq_dist / length_scale**2),  # d K / d log l
            K_f,  # d K / d log signal_variance
            noise_variance * np.eye(len(K)),  # d K / d log noise_variance
        )
        grad = np.array([0.5 * np.sum(W * d) for d in dK])
        return -lml, -grad

    def _optimize(self, X: np.ndarray, residual: np.ndarray) -> scipy.optimize.OptimizeResult:
        names = ("length_scale", "signal_variance", "noise_variance")
        start = np.log([getattr(self, name) for name in names])
        bounds = [tuple(np.log(_BOUNDS[name])) for name in names]
        import scipy.optimize  # only a fit that optimises loads it

        return scipy.optimize.minimize(
            self._neg_lml_and_grad,
            np.clip(start, [b[0] for b in bounds], [b[1] for b in bounds]),
            args=(X, residual),
            jac=True,
            method="L-BFGS-B",
            bounds=bounds,
        )

    def log_marginal_likelihood(self) -> float:
        """``log p(Y | X)`` of the fitted data at the current hyperparameters, summed over outputs.

        (The value that :meth:`fit` reported.)
        """
        self._require_fitted()
        if self._low_rank is not None:
            return self._low_rank.log_marginal_likelihood
        assert self._L is not None and self._alpha is not None  # an exact fit sets both
        return self._lml_from_factor(self._L, self._residual, self._alpha)

    # -- prediction ---------------------------------------------------------------------------

    @property
    def inducing_inputs(self) -> np.ndarray:
        """The training inputs the prediction uses, shape (m, D_in): all T for ``"exact"``,
        the pivots of the Nyström factor for ``"low_rank"``."""
        self._require_fitted()
        assert self._X is not None
        return (self._X if self._low_rank is None else self._low_rank.Z).copy()

    @property
    def prior_mean(self) -> np.ndarray:
        """The prior mean ``m`` in use, shape (D_out,): what :meth:`predict` returns far away."""
        self._require_fitted()
        return self._prior_mean.copy()

    def _require_fitted(self) -> None:
        if self._X is None:
            raise NotFittedError("GaussianProcess: call fit() before predicting")

    def predict(self, X: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Predictive mean, Eq. (6), and variance, Eq. (7), of the latent function.

        Args:
            X: one query of shape (D_in,) or a batch of shape (M, D_in).

        Returns:
            ``(mean, variance)``: shapes (D_out,) each for one query, (M, D_out) each for a
            batch. The variance excludes the observation noise (it is that of ``f``, not of a
            new noisy observation), is the same for every output, and is floored at
            :data:`~wam_mic.learning.hyperparameters.VARIANCE_FLOOR` ``* signal_variance``
            against round-off so that its inverse stays finite.
        """
        self._require_fitted()
        assert self._X is not None
        X = finite_array(X, "query", ndim=(1, 2))
        single = X.ndim == 1
        if X.shape[-1] != self._X.shape[1]:
            raise InputError(
                f"query: expected input dimension {self._X.shape[1]}, got {X.shape[-1]}"
            )
        if single and self._low_rank is not None:
            mean_one, variance_one = self.predict_one(X)
            if self._single_output:
                # One output, one query: numpy scalars, as the batch path's [0] gives them.
                return mean_one[0], cast(np.ndarray, np.float64(variance_one))
            return mean_one, np.full(mean_one.shape[0], variance_one)
        X = np.atleast_2d(X)
        if self._low_rank is not None:
            residual_mean, latent = self._low_rank.predict(
                X, self.length_scale, self.signal_variance
            )
            mean = self._prior_mean + residual_mean
            floored = np.maximum(latent, VARIANCE_FLOOR * self.signal_variance)
        else:
            mean, floored = self._exact_batch(X)
        variance = np.broadcast_to(floored[:, None], mean.shape).copy()
        if self._single_output:
            mean, variance = mean[:, 0], variance[:, 0]
        if single:
            return mean[0], variance[0]
        return mean, variance

    def _exact_batch(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The exact GP's mean (M, D_out) and floored variance (M,) at queries X (M, D_in)."""
        assert self._X is not None and self._L is not None  # fitted, exact
        k_star = self._kernel(X, self._X, self.length_scale, self.signal_variance)  # (M, T)
        mean = self._prior_mean + k_star @ self._alpha
        v = scipy.linalg.solve_triangular(self._L, k_star.T, lower=True, check_finite=False)
        variance = self.signal_variance - np.einsum("tm,tm->m", v, v)
        return mean, np.maximum(variance, VARIANCE_FLOOR * self.signal_variance)

    def predict_one(self, x: np.ndarray) -> tuple[np.ndarray, float]:
        """:meth:`predict` of one query, unchecked: for a caller that guarantees its input,
        such as a policy behind :class:`~wam_mic.policy.tracking_loss.TrackingLossGuard` at
        1 kHz, where the checks of :meth:`predict` are a large share of a query's time.

        Args:
            x: a finite float64 array of shape (D_in,), D_in that of the fitted data, and the
                GP fitted; none of it is checked (anything else gives undefined results).

        Returns:
            ``(mean, variance)``: the mean of every output, shape (D_out,) (also for a GP
            fitted on one output), and the variance they share, a float; the numbers of
            :meth:`predict`, bit for bit.
        """
        if self._low_rank is None:
            batch_mean, batch_variance = self._exact_batch(x[None])
            return batch_mean[0], float(batch_variance[0])
        mean, variance = self._low_rank.predict_one(x, self.length_scale, self.signal_variance)
        return self._prior_mean + mean, float(max(variance, VARIANCE_FLOOR * self.signal_variance))
