"""Gaussian mixture model, fitted by scikit-learn's EM from our start (GMR: ``gmr``)."""

from __future__ import annotations

import operator
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike
from scipy.special import logsumexp

from wam_mic import _reuse
from wam_mic._validate import finite_array, positive_scalar, spd_matrix
from wam_mic.errors import InputError
from wam_mic.learning.gaussian import log_joint
from wam_mic.learning.gmr import Conditional, Conditioner, check_indices
from wam_mic.learning.hyperparameters import GMMInit

# Added to every component's effective sample count in the M-step, as scikit-learn does, so a
# component that loses all responsibility divides by a tiny number instead of by zero.
_NK_FLOOR = 10.0 * np.finfo(float).eps
_WEIGHT_SUM_TOL = 1e-8


@dataclass(frozen=True, eq=False)
class GaussianMixture:
    """A Gaussian mixture ``p(x) = sum_k w_k N(x | mu_k, Sigma_k)`` in ``D`` dimensions.

    Build one from known parameters, or fit one with :meth:`fit` (EM). Immutable; the Cholesky
    factors of the covariances are computed once on construction.
    """

    weights: np.ndarray
    """Mixing weights ``w_k``, shape (K,), each > 0, summing to 1."""
    means: np.ndarray
    """Component means ``mu_k``, shape (K, D), units of the data."""
    covariances: np.ndarray
    """Component covariances ``Sigma_k``, shape (K, D, D), symmetric positive definite."""
    log_likelihood: float = float("nan")
    """Mean log-likelihood per sample of the data these parameters were fitted to (NaN when
    built from given parameters)."""
    n_iter: int = 0
    """Number of EM iterations run (0 when built from given parameters)."""
    converged: bool = False
    """Whether EM stopped because the mean log-likelihood changed by less than ``tol``."""
    _chol: np.ndarray = field(init=False, repr=False, compare=False)
    _cache: dict[tuple[int, ...], Conditioner] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        # Copies: the arrays are frozen below, and the caller's must stay writeable.
        weights = finite_array(self.weights, "weights", ndim=1).copy()
        means = finite_array(self.means, "means", ndim=2).copy()
        covariances = finite_array(self.covariances, "covariances", ndim=3).copy()
        n_components, dim = means.shape
        if n_components < 1 or dim < 1:
            raise InputError(f"means: expected shape (K, D) with K, D >= 1, got {means.shape}")
        if weights.shape != (n_components,):
            raise InputError(f"weights: expected shape ({n_components},), got {weights.shape}")
        if np.any(weights <= 0.0):
            raise InputError(f"weights: every weight must be > 0 (got min {weights.min():.3g})")
        if abs(float(weights.sum()) - 1.0) > _WEIGHT_SUM_TOL:
            raise InputError(f"weights: must sum to 1, got {float(weights.sum()):.12g}")
        if covariances.shape != (n_components, dim, dim):
            raise InputError(
                f"covariances: expected shape ({n_components}, {dim}, {dim}), "
                f"got {covariances.shape}"
            )
        for k in range(n_components):
            spd_matrix(covariances[k], f"covariances[{k}]", dim)
        chol = np.linalg.cholesky(covariances)
        for name, value in (("weights", weights), ("means", means), ("covariances", covariances)):
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        chol.setflags(write=False)
        object.__setattr__(self, "_chol", chol)
        object.__setattr__(self, "_cache", {})

    @property
    def n_components(self) -> int:
        """Number of components ``K``."""
        return self.means.shape[0]

    @property
    def dim(self) -> int:
        """Dimension ``D`` of the data."""
        return self.means.shape[1]

    # ------------------------------------------------------------------ fitting

    @classmethod
    def initial(
        cls,
        X: ArrayLike,
        n_components: int,
        *,
        init: GMMInit = GMMInit.KMEANS_PLUSPLUS,
        lengths: Sequence[int] | None = None,
        reg_covar: float = 1e-6,
        seed: int | np.random.Generator | None = None,
    ) -> GaussianMixture:
        """The mixture EM starts from: a hard partition of ``X`` (see
        :class:`~wam_mic.learning.hyperparameters.GMMInit`) turned into weights, means and
        covariances (+ ``reg_covar`` on the diagonal) by one M-step.

        Arguments as for :meth:`fit`. The result has ``n_iter`` = 0 and ``log_likelihood`` the
        mean log-likelihood of ``X`` under it.
        """
        X, n_components, reg_covar = _check_data(X, n_components, reg_covar)
        if not isinstance(init, GMMInit):
            raise InputError(f"init: expected a GMMInit, got {init!r}")
        if init is GMMInit.TIME_BASED:
            labels = _time_based_labels(X.shape[0], n_components, lengths)
        else:
            labels = _kmeans_labels(X, n_components, seed)
        resp = np.zeros((X.shape[0], n_components))
        resp[np.arange(X.shape[0]), labels] = 1.0
        weights, means, covariances = _m_step(X, resp, reg_covar)
        chol = _cholesky_all(covariances)
        log_norm = logsumexp(log_joint(X, weights, means, chol), axis=1)
        return cls(weights, means, covariances, log_likelihood=float(np.mean(log_norm)))

    @classmethod
    def fit(
        cls,
        X: ArrayLike,
        n_components: int,
        *,
        init: GMMInit = GMMInit.KMEANS_PLUSPLUS,
        lengths: Sequence[int] | None = None,
        reg_covar: float = 1e-6,
        tol: float = 1e-6,
        max_iter: int = 500,
        seed: int | np.random.Generator | None = None,
    ) -> GaussianMixture:
        """Fit a mixture of ``n_components`` full-covariance Gaussians to ``X`` by EM.

        EM is scikit-learn's (``sklearn.mixture.GaussianMixture``), started from
        :meth:`initial` through its ``weights_init``, ``means_init`` and ``precisions_init``.
        Each iteration is an E-step (responsibilities, in log space) on the current parameters
        followed by an M-step that adds ``reg_covar`` to every covariance's diagonal; EM stops
        when the mean log-likelihood per sample, evaluated in the E-step, changes by less than
        ``tol`` from the previous iteration's, or after ``max_iter`` iterations.

        Args:
            X: data, shape (N, D), N >= n_components and N >= 2.
            n_components: number of components ``K`` >= 1.
            init: the start, :class:`~wam_mic.learning.hyperparameters.GMMInit`.
            lengths: for ``GMMInit.TIME_BASED``, the lengths of the consecutive sequences
                (demonstrations) that make up ``X``, summing to N; None for one sequence.
            reg_covar: > 0, added to the diagonal of every covariance estimate, the start's
                included (units of the data squared). It keeps each ``Sigma_k`` positive
                definite when a component collapses onto few samples, and bounds every
                conditional covariance of :meth:`condition` from below by ``reg_covar I``.
            tol: > 0, convergence threshold on the change of the mean log-likelihood [nats].
            max_iter: >= 1, maximum number of EM iterations.
            seed: seed or ``numpy.random.Generator`` of the k-means start
                (``GMMInit.KMEANS_PLUSPLUS``); the time-based start is deterministic and
                ignores it. EM itself draws nothing.

        Returns:
            The fitted mixture, with ``log_likelihood`` the mean log-likelihood of ``X`` under
            the returned parameters, ``n_iter`` and ``converged``.

        Raises:
            InputError: bad data or arguments (the message names the field).
        """
        from threadpoolctl import threadpool_limits  # a dependency of scikit-learn

        tol = positive_scalar(tol, "tol")
        max_iter = _positive_int(max_iter, "max_iter")

        def fit() -> GaussianMixture:
            # One thread for k-means (OpenMP) and EM (BLAS): at these sizes (N ~ 1e3-1e4,
            # D ~ 10) threads gain nothing, and on a busy machine they spin against the others.
            with threadpool_limits(limits=1):
                return cls._fit(X, n_components, init, lengths, reg_covar, tol, max_iter, seed)

        # A process running many variants (a sweep worker) fits each distinct data set once.
        key = _fit_key(X, n_components, init, lengths, reg_covar, tol, max_iter, seed)
        return _reuse.reuse("gmm", key, fit, keep=8)

    @classmethod
    def _fit(cls, X, n_components, init, lengths, reg_covar, tol, max_iter, seed):
        """:meth:`fit` after its argument checks."""
        # Imported here: scikit-learn takes longer to import than the rest of wam_mic.
        from sklearn.exceptions import ConvergenceWarning
        from sklearn.mixture import GaussianMixture as SklearnGaussianMixture

        start = cls.initial(
            X, n_components, init=init, lengths=lengths, reg_covar=reg_covar, seed=seed
        )
        X = np.asarray(X, dtype=float)
        if X.shape[0] < 2:
            raise InputError("X: EM needs at least 2 samples")
        inverse_chol = np.linalg.inv(start._chol)
        em = SklearnGaussianMixture(
            n_components=start.n_components,
            covariance_type="full",
            tol=tol,
            reg_covar=float(reg_covar),
            max_iter=max_iter,
            n_init=1,
            # The three *_init below replace whatever this draws; it is the cheapest to draw.
            init_params="random_from_data",
            random_state=0,
            weights_init=start.weights,
            means_init=start.means,
            precisions_init=np.swapaxes(inverse_chol, 1, 2) @ inverse_chol,
        )
        with warnings.catch_warnings():
            # Not converging within max_iter is reported by ``converged``, not by a warning.
            warnings.simplefilter("ignore", ConvergenceWarning)
            em.fit(X)
        weights, means = em.weights_, em.means_
        covariances = 0.5 * (em.covariances_ + np.swapaxes(em.covariances_, 1, 2))
        log_likelihood = np.mean(
            logsumexp(log_joint(X, weights, means, _cholesky_all(covariances)), axis=1)
        )
        return cls(
            weights,
            means,
            covariances,
            log_likelihood=float(log_likelihood),
            n_iter=int(em.n_iter_),
            converged=bool(em.converged_),
        )

    # --------------------------------------------------------------- densities

    def log_density(self, X) -> np.ndarray:
        """Log probability density ``log p(x)`` of each row of ``X`` (N, D), shape (N,)."""
        X = self._check_points(X, "X")
        return logsumexp(log_joint(X, self.weights, self.means, self._chol), axis=1)

    def responsibilities(self, X) -> np.ndarray:
        """Posterior component probabilities ``p(k | x)`` of each row of ``X`` (N, D), shape
        (N, K), computed in log space so every row sums to 1 however far ``x`` is."""
        X = self._check_points(X, "X")
        log_prob = log_joint(X, self.weights, self.means, self._chol)
        return np.exp(log_prob - logsumexp(log_prob, axis=1, keepdims=True))

    # -------------------------------------------------------------- regression

    def condition(self, input_indices: ArrayLike, x_in: ArrayLike) -> Conditional:
        """GMR: the conditional of the output dimensions given ``x_in`` on ``input_indices``.

        The output dimensions are the others, in increasing order. With the component
        conditionals ``mu_k(x) = mu_k^O + Sigma_k^{OI} (Sigma_k^{II})^-1 (x - mu_k^I)``,
        ``Sigma_k^{O|I} = Sigma_k^{OO} - Sigma_k^{OI} (Sigma_k^{II})^-1 Sigma_k^{IO}`` and the
        responsibilities ``h_k(x) ∝ w_k N(x | mu_k^I, Sigma_k^{II})``, the result is the
        moment-matched Gaussian (law of total covariance)

            mu(x)    = sum_k h_k mu_k(x),
            Sigma(x) = sum_k h_k (Sigma_k^{O|I} + mu_k mu_k^T) - mu mu^T,

        evaluated as ``sum_k h_k Sigma_k^{O|I} + sum_k h_k (mu_k - mu)(mu_k - mu)^T``, which is
        the same matrix without the cancellation of large terms far from the data.

        ``h`` is a softmax of log densities (Cholesky factors, log-sum-exp), so far from every
        component it tends to the component of largest log density instead of 0/0, and
        ``Sigma(x)`` to that component's ``Sigma_k^{O|I}``; the Mahalanobis terms are scaled
        so they cannot overflow for any finite query. ``Sigma(x) >= reg_covar I`` for a fitted
        mixture.

        Args:
            input_indices: the conditioned dimensions, distinct integers in [0, D), shape
                (D_in,) with 1 <= D_in < D.
            x_in: their values, shape (D_in,) for one query or (M, D_in) for a batch.

        Returns:
            ``Conditional(mean, covariance)`` of shapes (D_out,) and (D_out, D_out), or (M,
            D_out) and (M, D_out, D_out) for a batch.

        Raises:
            InputError: bad indices or query, or a query so far (|x_in| ~ 1e300) that the
                conditional mean, which is affine in ``x_in``, overflows float64.
        """
        return self.conditioner(input_indices).condition(x_in)

    def conditioner(self, input_indices) -> Conditioner:
        """The :class:`Conditioner` of ``input_indices`` (as for :meth:`condition`), built on
        the first call and kept: the query-independent terms of GMR on those inputs."""
        indices = check_indices(input_indices, self.dim)
        key = tuple(indices.tolist())
        conditioner = self._cache.get(key)
        if conditioner is None:
            conditioner = self._cache[key] = Conditioner(
                self.weights, self.means, self.covariances, indices
            )
        return conditioner

    # ---------------------------------------------------------------- internals

    def _check_points(self, X, name: str) -> np.ndarray:
        X = finite_array(X, name, ndim=2)
        if X.shape[1] != self.dim:
            raise InputError(f"{name}: expected {self.dim} columns, got {X.shape[1]}")
        return X


# ---------------------------------------------------------------------- helpers


def _fit_key(X, n_components, init, lengths, reg_covar, tol, max_iter, seed) -> tuple | None:
    """Everything :meth:`GaussianMixture.fit` reads, by value (the data by SHA-256); ``None``
    when a call cannot be keyed: a generator as ``seed`` (its state changes as it draws), or
    arguments that are not plain numbers and arrays (the fit then raises as it does)."""
    numbers = (n_components, reg_covar, tol, max_iter) + (() if seed is None else (seed,))
    if not isinstance(init, GMMInit) or not all(_plain_number(v) for v in numbers):
        return None
    if not (seed is None or isinstance(seed, int | np.integer)):
        return None
    if lengths is not None and any(isinstance(n, bool | np.bool_) for n in lengths):
        return None
    try:
        data = np.asarray(X, dtype=float)
        sizes = None if lengths is None else tuple(operator.index(n) for n in lengths)
        return (
            _reuse.digest(data),
            operator.index(n_components),
            init,
            sizes,
            float(reg_covar),
            float(tol),
            int(max_iter),
            None if seed is None else int(seed),
        )
    except (TypeError, ValueError):
        return None


def _plain_number(value) -> bool:
    return isinstance(value, int | float | np.integer | np.floating) and not isinstance(
        value, bool | np.bool_
    )


def _m_step(X: np.ndarray, resp: np.ndarray, reg_covar: float):
    """Weights (K,), means (K, D) and covariances (K, D, D) from responsibilities (N, K): the
    M-step of scikit-learn's EM, applied once to the start's hard partition."""
    nk = resp.sum(axis=0) + _NK_FLOOR
    means = (resp.T @ X) / nk[:, None]
    covariances = np.empty((resp.shape[1], X.shape[1], X.shape[1]))
    for k in range(resp.shape[1]):
        diff = X - means[k]
        cov = (resp[:, k] * diff.T) @ diff / nk[k]
        covariances[k] = 0.5 * (cov + cov.T)
        covariances[k].flat[:: X.shape[1] + 1] += reg_covar
    weights = nk / nk.sum()
    return weights, means, covariances


def _cholesky_all(covariances: np.ndarray) -> np.ndarray:
    try:
        return np.linalg.cholesky(covariances)
    except np.linalg.LinAlgError:
        raise InputError(
            "reg_covar: an EM covariance estimate is not positive definite; increase reg_covar "
            "or rescale the data"
        ) from None


def _positive_int(value, name: str) -> int:
    try:
        number = operator.index(value)
    except TypeError:
        raise InputError(f"{name}: expected an integer, got {value!r}") from None
    if number < 1:
        raise InputError(f"{name}: must be >= 1, got {number}")
    return number


def _check_data(X, n_components, reg_covar) -> tuple[np.ndarray, int, float]:
    X = finite_array(X, "X", ndim=2)
    n_components = _positive_int(n_components, "n_components")
    reg_covar = positive_scalar(reg_covar, "reg_covar")
    if X.shape[1] < 1:
        raise InputError("X: has no columns")
    if X.shape[0] < n_components:
        raise InputError(f"X: {X.shape[0]} samples, fewer than n_components = {n_components}")
    return X, n_components, reg_covar


def _time_based_labels(n_samples: int, n_components: int, lengths) -> np.ndarray:
    """Labels (N,): sample ``i`` of a sequence of length ``T`` goes to ``floor(K i / T)``."""
    if lengths is None:
        lengths = [n_samples]
    lengths = [_positive_int(n, "lengths") for n in np.atleast_1d(np.asarray(lengths)).tolist()]
    if sum(lengths) != n_samples:
        raise InputError(f"lengths: sum to {sum(lengths)}, but X has {n_samples} samples")
    labels = np.concatenate([(n_components * np.arange(n)) // n for n in lengths])
    missing = np.setdiff1d(np.arange(n_components), labels)
    if missing.size:
        raise InputError(
            f"lengths: sequences too short to seed {n_components} components by time "
            f"(the longest has {max(lengths)} samples)"
        )
    return labels


def _kmeans_labels(X: np.ndarray, n_components: int, seed) -> np.ndarray:
    """Labels (N,) of scikit-learn's k-means (k-means++ seeding, then Lloyd iterations)."""
    from sklearn.cluster import KMeans

    if np.unique(X, axis=0).shape[0] < n_components:
        raise InputError(f"X: fewer than n_components = {n_components} distinct samples")
    # default_rng accepts an int, a Generator or None, as ``seed`` does; KMeans wants an int.
    random_state = int(np.random.default_rng(seed).integers(2**32))
    kmeans = KMeans(n_clusters=n_components, n_init=1, random_state=random_state).fit(X)
    return kmeans.labels_
