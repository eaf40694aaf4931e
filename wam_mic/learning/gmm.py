"""Gaussian mixture model, fitted by scikit-learn's EM, and Gaussian mixture regression (GMR)."""

from __future__ import annotations

import math
import operator
import warnings
from dataclasses import dataclass, field
from enum import Enum
from typing import NamedTuple

import numpy as np
import scipy.linalg
from scipy.special import logsumexp

from wam_mic._validate import finite_array, positive_scalar, spd_matrix
from wam_mic.errors import InputError

_LOG_2PI = math.log(2.0 * math.pi)
# Added to every component's effective sample count in the M-step, as scikit-learn does, so a
# component that loses all responsibility divides by a tiny number instead of by zero.
_NK_FLOOR = 10.0 * np.finfo(float).eps
_WEIGHT_SUM_TOL = 1e-8


class GMMInit(Enum):
    """How EM is started: a hard partition of the samples, turned into the initial weights,
    means and covariances by one M-step (:meth:`GaussianMixture.initial`)."""

    KMEANS_PLUSPLUS = "kmeans++"
    """k-means clusters: scikit-learn's ``KMeans`` (one run of k-means++ seeding, then Lloyd
    iterations to convergence). The only initialisation that uses ``seed``."""
    TIME_BASED = "time_based"
    """Calinon's time-based seeding: each sequence of consecutive samples (see ``lengths``) is
    cut into ``n_components`` segments of equal duration, and segment ``k`` of every sequence
    seeds component ``k``. Deterministic (``seed`` is unused); suited to trajectories."""


class Conditional(NamedTuple):
    """A Gaussian approximation of the GMR conditional ``p(x_out | x_in)``."""

    mean: np.ndarray
    """Conditional mean, shape (D_out,) or (M, D_out), units of the output dimensions."""
    covariance: np.ndarray
    """Full conditional covariance, shape (D_out, D_out) or (M, D_out, D_out)."""


@dataclass(frozen=True)
class _ConditioningCache:
    """The query-independent parts of conditioning on one set of input dimensions."""

    input_indices: np.ndarray  # (D_in,)
    output_indices: np.ndarray  # (D_out,)
    chol_in: np.ndarray  # (K, D_in, D_in), lower Cholesky factors of Sigma_k^{II}
    log_const: np.ndarray  # (K,), log w_k - log det L_k - D_in/2 log 2π
    gain: np.ndarray  # (K, D_out, D_in), Sigma_k^{OI} (Sigma_k^{II})^-1
    covariance_cond: np.ndarray  # (K, D_out, D_out), Sigma_k^{OO} - gain_k Sigma_k^{IO}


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
    _cache: dict = field(init=False, repr=False, compare=False)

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
        X,
        n_components: int,
        *,
        init: GMMInit = GMMInit.KMEANS_PLUSPLUS,
        lengths=None,
        reg_covar: float = 1e-6,
        seed: int | np.random.Generator | None = None,
    ) -> GaussianMixture:
        """The mixture EM starts from: a hard partition of ``X`` (see :class:`GMMInit`) turned
        into weights, means and covariances (+ ``reg_covar`` on the diagonal) by one M-step.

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
        log_norm = logsumexp(_log_joint(X, weights, means, chol), axis=1)
        return cls(weights, means, covariances, log_likelihood=float(np.mean(log_norm)))

    @classmethod
    def fit(
        cls,
        X,
        n_components: int,
        *,
        init: GMMInit = GMMInit.KMEANS_PLUSPLUS,
        lengths=None,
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
            init: the start, :class:`GMMInit`.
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
        # Imported here: scikit-learn takes longer to import than the rest of wam_mic.
        from sklearn.exceptions import ConvergenceWarning
        from sklearn.mixture import GaussianMixture as SklearnGaussianMixture

        tol = positive_scalar(tol, "tol")
        max_iter = _positive_int(max_iter, "max_iter")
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
            logsumexp(_log_joint(X, weights, means, _cholesky_all(covariances)), axis=1)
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
        return logsumexp(_log_joint(X, self.weights, self.means, self._chol), axis=1)

    def responsibilities(self, X) -> np.ndarray:
        """Posterior component probabilities ``p(k | x)`` of each row of ``X`` (N, D), shape
        (N, K), computed in log space so every row sums to 1 however far ``x`` is."""
        X = self._check_points(X, "X")
        log_prob = _log_joint(X, self.weights, self.means, self._chol)
        return np.exp(log_prob - logsumexp(log_prob, axis=1, keepdims=True))

    # -------------------------------------------------------------- regression

    def condition(self, input_indices, x_in) -> Conditional:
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
        cache = self._conditioning(input_indices)
        n_in = cache.input_indices.size
        x = finite_array(x_in, "x_in", ndim=(1, 2))
        single = x.ndim == 1
        x = np.atleast_2d(x)
        if x.shape[1] != n_in:
            raise InputError(
                f"x_in: expected {n_in} values per query (len(input_indices)), got {x.shape[1]}"
            )
        if x.shape[0] == 0:
            raise InputError("x_in: the batch of queries is empty")
        diff = x[:, None, :] - self.means[None][:, :, cache.input_indices]  # (M, K, D_in)
        log_prob = cache.log_const - 0.5 * _squared_mahalanobis(diff, cache.chol_in)
        log_h = log_prob - logsumexp(log_prob, axis=1, keepdims=True)
        h = np.exp(log_h)  # (M, K), rows sum to 1
        mean_k = self.means[:, cache.output_indices] + np.einsum("koi,mki->mko", cache.gain, diff)
        mean = np.einsum("mk,mko->mo", h, mean_k)
        deviation = np.sqrt(h)[:, :, None] * (mean_k - mean[:, None, :])
        covariance = np.einsum("mk,kij->mij", h, cache.covariance_cond) + np.einsum(
            "mki,mkj->mij", deviation, deviation
        )
        covariance = 0.5 * (covariance + np.swapaxes(covariance, 1, 2))
        bad = ~(np.all(np.isfinite(mean), axis=1) & np.all(np.isfinite(covariance), axis=(1, 2)))
        if np.any(bad):
            i = int(np.flatnonzero(bad)[0])
            raise InputError(
                f"x_in: query {i} (max |x_in| = {np.max(np.abs(x[i])):.3g}) is so far from the "
                "mixture that the conditional mean overflows float64"
            )
        if single:
            return Conditional(mean[0], covariance[0])
        return Conditional(mean, covariance)

    # ---------------------------------------------------------------- internals

    def _check_points(self, X, name: str) -> np.ndarray:
        X = finite_array(X, name, ndim=2)
        if X.shape[1] != self.dim:
            raise InputError(f"{name}: expected {self.dim} columns, got {X.shape[1]}")
        return X

    def _conditioning(self, input_indices) -> _ConditioningCache:
        """The query-independent conditioning terms for ``input_indices``, computed once."""
        indices = _check_indices(input_indices, self.dim)
        key = tuple(indices.tolist())
        cache = self._cache.get(key)
        if cache is not None:
            return cache
        outputs = np.setdiff1d(np.arange(self.dim), indices)
        n_in = indices.size
        K = self.n_components
        chol_in = np.empty((K, n_in, n_in))
        gain = np.empty((K, outputs.size, n_in))
        covariance_cond = np.empty((K, outputs.size, outputs.size))
        log_det = np.empty(K)
        for k in range(K):
            sigma = self.covariances[k]
            sigma_oi = sigma[np.ix_(outputs, indices)]
            chol_in[k] = np.linalg.cholesky(sigma[np.ix_(indices, indices)])
            gain[k] = scipy.linalg.cho_solve((chol_in[k], True), sigma_oi.T).T
            schur = sigma[np.ix_(outputs, outputs)] - gain[k] @ sigma_oi.T
            covariance_cond[k] = 0.5 * (schur + schur.T)
            log_det[k] = np.sum(np.log(np.diag(chol_in[k])))
        log_const = np.log(self.weights) - log_det - 0.5 * n_in * _LOG_2PI
        cache = _ConditioningCache(indices, outputs, chol_in, log_const, gain, covariance_cond)
        self._cache[key] = cache
        return cache


# ---------------------------------------------------------------------- helpers


def _squared_mahalanobis(diff: np.ndarray, chol: np.ndarray) -> np.ndarray:
    """``diff[m, k]^T Sigma_k^-1 diff[m, k]`` for ``diff`` (M, K, D) and lower Cholesky factors
    ``chol`` (K, D, D), shape (M, K); may be +inf, never NaN, for any finite ``diff``.

    Each query's differences are divided by ``s = max(1, max |diff|)`` before the triangular
    solves and the result multiplied by ``s^2``, so nothing overflows before the final
    product. If that product overflows for every component of a query, every log density is
    -inf and only the ordering survives: the smallest scaled distance gets 0, the rest +inf,
    which hands the query to the nearest component in the Mahalanobis sense.
    """
    scale = np.maximum(np.max(np.abs(diff), axis=(1, 2)), 1.0)  # (M,)
    scaled = diff / scale[:, None, None]
    q = np.empty(diff.shape[:2])
    for k in range(chol.shape[0]):
        z = scipy.linalg.solve_triangular(
            chol[k], scaled[:, k, :].T, lower=True, check_finite=False
        )
        q[:, k] = np.sum(z * z, axis=0)
    with np.errstate(over="ignore", invalid="ignore"):
        squared = (scale * scale)[:, None] * q
    squared[q == 0.0] = 0.0  # a query on a component's mean, even when scale^2 overflowed
    overflow = ~np.any(np.isfinite(squared), axis=1)
    if np.any(overflow):
        q_over = q[overflow]
        squared[overflow] = np.where(q_over == q_over.min(axis=1, keepdims=True), 0.0, np.inf)
    return squared


def _log_joint(X: np.ndarray, weights, means, chol) -> np.ndarray:
    """``log w_k + log N(x_n | mu_k, Sigma_k)`` for ``X`` (N, D), shape (N, K)."""
    diff = X[:, None, :] - means[None]
    log_det = np.sum(np.log(np.diagonal(chol, axis1=1, axis2=2)), axis=1)
    return (
        np.log(weights)
        - log_det
        - 0.5 * X.shape[1] * _LOG_2PI
        - 0.5 * _squared_mahalanobis(diff, chol)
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


def _check_indices(input_indices, dim: int) -> np.ndarray:
    raw = np.asarray(input_indices)
    if raw.ndim != 1 or raw.size == 0 or not np.issubdtype(raw.dtype, np.integer):
        raise InputError(
            f"input_indices: expected a non-empty 1-D sequence of integers, got {input_indices!r}"
        )
    indices = raw.astype(int)
    if np.any(indices < 0) or np.any(indices >= dim):
        raise InputError(
            f"input_indices: each index must lie in [0, {dim}), got {indices.tolist()}"
        )
    if np.unique(indices).size != indices.size:
        raise InputError(f"input_indices: repeated index in {indices.tolist()}")
    if indices.size >= dim:
        raise InputError(f"input_indices: all {dim} dimensions are inputs; none is left to predict")
    return indices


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
