"""Tests of the GMM (EM, GMR conditioning) and of the GMR minimal intervention baseline policy."""

from __future__ import annotations

import warnings

import gmr
import numpy as np
import pytest
import scipy.linalg
import scipy.stats
from scipy.optimize import linear_sum_assignment
from sklearn.mixture import GaussianMixture as SklearnGaussianMixture
from threadpoolctl import threadpool_limits

from wam_mic.errors import InputError, NotFittedError, NotSPDError
from wam_mic.gains.lqr import double_integrator
from wam_mic.learning.gmm import Conditioner, GaussianMixture
from wam_mic.learning.hyperparameters import GMMInit
from wam_mic.policy.command import ImpedanceCommand
from wam_mic.policy.gmr_mic import GMRPolicy

# ------------------------------------------------------------------------------ helpers


def random_mixture(rng: np.random.Generator, n_components: int, dim: int) -> GaussianMixture:
    """A random mixture with well-conditioned, strongly correlated covariances."""
    factors = rng.normal(size=(n_components, dim, dim))
    covariances = factors @ np.swapaxes(factors, 1, 2) + 0.2 * np.eye(dim)
    weights = rng.dirichlet(np.full(n_components, 2.0))
    means = 2.0 * rng.normal(size=(n_components, dim))
    return GaussianMixture(weights, means, covariances)


def as_gmr(mixture: GaussianMixture) -> gmr.GMM:
    return gmr.GMM(
        n_components=mixture.n_components,
        priors=mixture.weights,
        means=mixture.means,
        covariances=mixture.covariances,
    )


def component_conditional(mixture, k, input_indices, x_in):
    """Mean and covariance of component ``k`` conditioned on ``x_in``, by plain linear algebra."""
    inputs = np.asarray(input_indices)
    outputs = np.setdiff1d(np.arange(mixture.dim), inputs)
    sigma = mixture.covariances[k]
    s_oi = sigma[np.ix_(outputs, inputs)]
    s_ii = sigma[np.ix_(inputs, inputs)]
    mean = mixture.means[k, outputs] + s_oi @ np.linalg.solve(s_ii, x_in - mixture.means[k, inputs])
    covariance = sigma[np.ix_(outputs, outputs)] - s_oi @ np.linalg.solve(s_ii, s_oi.T)
    return mean, covariance


def input_log_densities(mixture, input_indices, x_in) -> np.ndarray:
    """``log w_k + log N(x_in | mu_k^I, Sigma_k^II)`` per component, by scipy."""
    inputs = np.asarray(input_indices)
    return np.array(
        [
            np.log(mixture.weights[k])
            + scipy.stats.multivariate_normal(
                mixture.means[k, inputs], mixture.covariances[k][np.ix_(inputs, inputs)]
            ).logpdf(x_in)
            for k in range(mixture.n_components)
        ]
    )


def min_jerk(t: np.ndarray, t0: float, t1: float) -> tuple[np.ndarray, np.ndarray]:
    """Minimum-jerk phase ``s(t)`` in [0, 1] from ``t0`` to ``t1`` [s], and ``ds/dt`` [1/s]."""
    s = np.clip((t - t0) / (t1 - t0), 0.0, 1.0)
    ds = (30 * s**2 - 60 * s**3 + 30 * s**4) / (t1 - t0)
    return 10 * s**3 - 15 * s**4 + 6 * s**5, ds


HAND_OFFSET = np.array([0.37, 0.0, 0.0])  # hand minus EE [m]: the bag between the handles
N_DEMOS, N_SAMPLES, DURATION = 5, 200, 8.0


@pytest.fixture(scope="module")
def demos():
    """Five noisy copies of a smooth lift (0.3 m along x3, 0.5-2.5 s) then carry (0.6 m along
    x2, 3.5-7.5 s) with a slow 1 cm sideways sway along x1: per-copy jitter of timing (50 ms),
    amplitude (3 %), sway phase and start (1 cm); the hand is the EE plus a constant offset
    plus 5 mm of white noise, and the recorded EE velocity carries 2 mm/s of sensor noise
    (without it, motionless phases have a velocity variance of exactly reg_covar)."""
    rng = np.random.default_rng(2018)
    t = np.linspace(0.0, DURATION, N_SAMPLES)
    hands, positions, velocities = [], [], []
    for _ in range(N_DEMOS):
        s3, ds3 = min_jerk(t, 0.5 + rng.normal(0, 0.05), 2.5 + rng.normal(0, 0.05))
        s2, ds2 = min_jerk(t, 3.5 + rng.normal(0, 0.05), 7.5 + rng.normal(0, 0.05))
        lift, carry = 0.3 * (1 + rng.normal(0, 0.03)), 0.6 * (1 + rng.normal(0, 0.03))
        start = np.array([0.55, -0.2, -0.45]) + rng.normal(0, 0.01, 3)
        sway, phase = 0.01 * (1 + rng.normal(0, 0.1)), rng.uniform(0, 2 * np.pi)
        omega = 2 * np.pi / DURATION
        x1 = sway * np.sin(omega * t + phase)
        x = start + np.stack([x1, carry * s2, lift * s3], axis=1)
        xd = np.stack([sway * omega * np.cos(omega * t + phase), carry * ds2, lift * ds3], axis=1)
        hands.append(x + HAND_OFFSET + rng.normal(0, 0.005, x.shape))
        positions.append(x)
        velocities.append(xd + rng.normal(0, 0.002, xd.shape))
    return hands, positions, velocities


@pytest.fixture(scope="module")
def policy(demos) -> GMRPolicy:
    return GMRPolicy().fit(*demos, n_components=4, seed=0)


def assert_close(actual, expected, rtol: float) -> None:
    """``actual`` equals ``expected`` within ``rtol`` of each entry, and within ``rtol`` of the
    largest entry for those near zero: round-off in a sum or product of arrays is relative to
    its largest terms, so an entry that cancels to ~0 keeps an error of that size."""
    expected = np.asarray(expected)
    np.testing.assert_allclose(actual, expected, rtol=rtol, atol=rtol * np.abs(expected).max())


def riccati_gains(Q: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    A, B = double_integrator()
    P = scipy.linalg.solve_continuous_are(A, B, Q, R)
    K = np.linalg.solve(R, B.T @ P)
    return K[:, :3], K[:, 3:]


# ------------------------------------------------------------------- GMR vs gmr


@pytest.mark.parametrize(
    ("n_components", "dim", "input_indices"),
    [(1, 3, [0]), (3, 5, [1, 3]), (4, 9, [0, 1, 2]), (5, 6, [5, 0, 2])],
)
def test_condition_matches_gmr_package(n_components, dim, input_indices):
    rng = np.random.default_rng(n_components * 100 + dim)
    mixture = random_mixture(rng, n_components, dim)
    reference = as_gmr(mixture)
    # Queries drawn from the mixture itself, so that several components share them.
    samples = reference.sample(30)
    queries = samples[:, input_indices] + 0.5 * rng.normal(size=(30, len(input_indices)))
    mean, covariance = mixture.condition(input_indices, queries)
    # Absolute 1e-9: means and covariances here are O(1)-O(10), where the two implementations'
    # round-off is ~1e-14; a wrong formula is off by O(0.1).
    assert mean.shape == (30, dim - len(input_indices))
    assert covariance.shape == (30, dim - len(input_indices), dim - len(input_indices))
    np.testing.assert_allclose(mean, reference.predict(input_indices, queries), rtol=0, atol=1e-9)
    for m, query in enumerate(queries):
        expected = reference.condition(input_indices, query).to_mvn()
        single_mean, single_covariance = mixture.condition(input_indices, query)
        np.testing.assert_allclose(single_mean, expected.mean, rtol=0, atol=1e-9)
        np.testing.assert_allclose(single_covariance, expected.covariance, rtol=0, atol=1e-9)
        np.testing.assert_allclose(covariance[m], expected.covariance, rtol=0, atol=1e-9)


def test_log_density_and_responsibilities_match_scipy():
    rng = np.random.default_rng(7)
    mixture = random_mixture(rng, 4, 5)
    X = as_gmr(mixture).sample(50)
    per_component = np.stack(
        [
            np.log(w) + scipy.stats.multivariate_normal(mu, sigma).logpdf(X)
            for w, mu, sigma in zip(
                mixture.weights, mixture.means, mixture.covariances, strict=True
            )
        ],
        axis=1,
    )
    expected = scipy.special.logsumexp(per_component, axis=1)
    # Log densities are O(10) and may cross zero: relative 1e-12 with the same absolute floor.
    np.testing.assert_allclose(mixture.log_density(X), expected, rtol=1e-12, atol=1e-12)
    # Responsibilities lie in [0, 1], many near 0: absolute only (scipy's round-off in the
    # log densities, ~1e-14 on O(10), moves them by less than 1e-12).
    np.testing.assert_allclose(
        mixture.responsibilities(X), np.exp(per_component - expected[:, None]), rtol=0, atol=1e-12
    )


# ---------------------------------------------------------------------------- EM

TRUE_WEIGHTS = np.array([0.5, 0.3, 0.2])
TRUE_MEANS = np.array([[0.0, 0.0, 0.0], [12.0, 0.0, 4.0], [0.0, 12.0, -6.0]])
TRUE_COVARIANCES = np.array(
    [
        [[1.0, 0.5, 0.0], [0.5, 1.0, 0.2], [0.0, 0.2, 0.5]],
        [[0.6, -0.2, 0.1], [-0.2, 0.4, 0.0], [0.1, 0.0, 0.3]],
        [[0.3, 0.0, 0.0], [0.0, 0.8, -0.3], [0.0, -0.3, 0.5]],
    ]
)


@pytest.mark.parametrize("init", list(GMMInit))
def test_em_recovers_a_well_separated_mixture(init):
    """Along the line between any two means, they are >= 7 (sigma_a + sigma_b) apart, so a
    sample falls on the wrong side of the boundary with probability ~Phi(-7) ~ 1e-12 and EM's
    estimates are the per-component sample estimates. Their standard errors are
    sqrt(w (1 - w) / N) for a weight, sqrt(Sigma_ii / N_k) for a mean and
    sqrt((Sigma_ii Sigma_jj + Sigma_ij^2) / N_k) for a covariance entry (Gaussian data); five
    of them bound each of the 3 + 9 + 18 distinct entries, a false alarm < 30 * 6e-7."""
    rng = np.random.default_rng(11)
    n_samples = 4000
    labels = rng.choice(3, size=n_samples, p=TRUE_WEIGHTS)
    X = np.empty((n_samples, 3))
    for k in range(3):
        X[labels == k] = rng.multivariate_normal(
            TRUE_MEANS[k], TRUE_COVARIANCES[k], size=np.sum(labels == k)
        )
    # Time-based seeding on shuffled samples is a poor start: EM has to do the work.
    fit = GaussianMixture.fit(X, 3, init=init, tol=1e-8, seed=3)
    assert fit.converged
    cost = np.linalg.norm(TRUE_MEANS[:, None] - fit.means[None], axis=2)
    _, order = linear_sum_assignment(cost)
    weights, means, covariances = fit.weights[order], fit.means[order], fit.covariances[order]
    n_k = n_samples * TRUE_WEIGHTS
    se_weights = np.sqrt(TRUE_WEIGHTS * (1 - TRUE_WEIGHTS) / n_samples)
    assert np.all(np.abs(weights - TRUE_WEIGHTS) < 5 * se_weights)
    variances = np.diagonal(TRUE_COVARIANCES, axis1=1, axis2=2)
    se_means = np.sqrt(variances / n_k[:, None])
    assert np.all(np.abs(means - TRUE_MEANS) < 5 * se_means)
    se_covariances = np.sqrt(
        (variances[:, :, None] * variances[:, None, :] + TRUE_COVARIANCES**2) / n_k[:, None, None]
    )
    assert np.all(np.abs(covariances - TRUE_COVARIANCES) < 5 * se_covariances)


def overlapping_data(seed: int, spread: float = 1.0) -> np.ndarray:
    """600 samples of four overlapping 2-D Gaussians, their centres ``spread`` times apart."""
    rng = np.random.default_rng(seed)
    centres = spread * np.array([[0.0, 0.0], [1.5, 0.5], [0.5, 2.0], [2.5, 2.0]])
    return np.concatenate(
        [rng.multivariate_normal(c, [[0.6, 0.2], [0.2, 0.4]], size=150) for c in centres]
    )


def em_step(X, weights, means, covariances, reg_covar):
    """One EM iteration written out: responsibilities by scipy's densities, then the M-step
    with ``reg_covar`` on every covariance's diagonal."""
    log_prob = np.stack(
        [
            np.log(w) + scipy.stats.multivariate_normal(mu, sigma).logpdf(X)
            for w, mu, sigma in zip(weights, means, covariances, strict=True)
        ],
        axis=1,
    )
    resp = np.exp(log_prob - scipy.special.logsumexp(log_prob, axis=1, keepdims=True))
    n_k = resp.sum(axis=0)
    new_means = (resp.T @ X) / n_k[:, None]
    new_covariances = np.stack(
        [
            (resp[:, k] * (X - new_means[k]).T) @ (X - new_means[k]) / n_k[k]
            + reg_covar * np.eye(X.shape[1])
            for k in range(len(weights))
        ]
    )
    return n_k / len(X), new_means, new_covariances


def last_em_step(X, fit, **kwargs) -> float:
    """Max-norm change of the parameters in ``fit``'s last EM iteration (refitted to n - 1)."""
    before = GaussianMixture.fit(X, fit.n_components, max_iter=fit.n_iter - 1, **kwargs)
    return max(
        np.abs(getattr(fit, name) - getattr(before, name)).max()
        for name in ("weights", "means", "covariances")
    )


def test_time_based_start_is_one_m_step_of_the_time_partition():
    """Two sequences of 7 and 10 samples, 3 components: sample i of a sequence of length T
    seeds component floor(3 i / T); each component starts at its samples' mean and (biased)
    covariance plus reg_covar I, weighted by its share of the samples."""
    X = np.random.default_rng(8).normal(size=(17, 2))
    lengths = [7, 10]
    labels = np.concatenate([(3 * np.arange(n)) // n for n in lengths])
    start = GaussianMixture.initial(X, 3, init=GMMInit.TIME_BASED, lengths=lengths, reg_covar=1e-3)
    for k in range(3):
        members = X[labels == k]
        # Sums of <= 10 O(1) numbers in two orders: round-off ~1e-16, checked to 1e-12.
        assert start.weights[k] == pytest.approx(len(members) / len(X), rel=1e-12)
        np.testing.assert_allclose(start.means[k], members.mean(axis=0), rtol=0, atol=1e-12)
        expected = np.cov(members.T, bias=True) + 1e-3 * np.eye(2)
        np.testing.assert_allclose(start.covariances[k], expected, rtol=0, atol=1e-12)


def sklearn_em(start: GaussianMixture, X, **kwargs):
    """scikit-learn's own EM from ``start``, set up independently of our fit (precisions by
    numpy's inverse, not from our Cholesky factors), on one thread as our fit runs."""
    reference = SklearnGaussianMixture(
        n_components=start.n_components,
        covariance_type="full",
        weights_init=start.weights,
        means_init=start.means,
        precisions_init=np.linalg.inv(start.covariances),
        **kwargs,
    )
    with threadpool_limits(limits=1):
        return reference.fit(X)


@pytest.mark.parametrize("init", list(GMMInit))
def test_em_matches_sklearn_from_the_same_start(init):
    """Same start, reg_covar, tol and stopping rule as scikit-learn's EM run directly.

    After a fixed number of iterations (tol too small to stop earlier) both must agree to
    1e-10: their round-off is ~1e-15 on these O(1) parameters, which EM's first steps do not
    amplify by 1e5, while a wrong start, reg_covar or step shows at 1e-4 or more.

    Run to convergence, not the iteration count: the two runs' round-off differs (and
    differs between CPUs), so the iteration at which the change of the mean log-likelihood
    first falls below ``tol`` can move by one. The parameters then differ by up to about one
    EM step (measured; twice it, as EM's steps shrink only asymptotically), and the mean
    log-likelihood by less than ``tol``."""
    X = overlapping_data(5)
    kwargs = {"init": init, "reg_covar": 1e-4, "seed": 9}
    start = GaussianMixture.initial(X, 4, **kwargs)
    for max_iter in (1, 5, 20):
        fit = GaussianMixture.fit(X, 4, tol=1e-12, max_iter=max_iter, **kwargs)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # sklearn's ConvergenceWarning: on purpose here
            reference = sklearn_em(start, X, reg_covar=1e-4, tol=1e-12, max_iter=max_iter)
        assert fit.n_iter == reference.n_iter_ == max_iter
        for ours, theirs in (
            (fit.weights, reference.weights_),
            (fit.means, reference.means_),
            (fit.covariances, reference.covariances_),
        ):
            np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-10)
        assert fit.log_likelihood == pytest.approx(reference.score(X), rel=0, abs=1e-10)

    fit = GaussianMixture.fit(X, 4, tol=1e-6, max_iter=1000, **kwargs)
    assert fit.converged
    assert fit.n_iter > 10  # overlapping components: the comparison covers many EM steps
    reference = sklearn_em(start, X, reg_covar=1e-4, tol=1e-6, max_iter=1000)
    assert reference.converged_
    assert abs(fit.n_iter - reference.n_iter_) <= 1
    assert abs(fit.log_likelihood - reference.score(X)) < 1e-6
    step = 2.0 * last_em_step(X, fit, tol=1e-6, **kwargs)
    np.testing.assert_allclose(fit.weights, reference.weights_, rtol=0, atol=step)
    np.testing.assert_allclose(fit.means, reference.means_, rtol=0, atol=step)
    np.testing.assert_allclose(fit.covariances, reference.covariances_, rtol=0, atol=step)


def test_fitted_mixture_is_a_fixed_point_of_em_with_reg_covar():
    """One more EM iteration, written out in this test with reg_covar added to the diagonal
    (the regularisation the fit documents), moves the fitted parameters by no more than EM's
    last step did (twice it, as the steps shrink only asymptotically; plus 1e-12 for the
    round-off of scipy's densities on O(1) parameters)."""
    X = overlapping_data(7, spread=2.0)  # about 1 sample in 8 shared between components
    kwargs = {"init": GMMInit.KMEANS_PLUSPLUS, "reg_covar": 1e-2, "seed": 4}
    fit = GaussianMixture.fit(X, 4, tol=1e-9, max_iter=5000, **kwargs)
    assert fit.converged
    assert np.mean(fit.responsibilities(X).max(axis=1) < 0.99) > 0.05
    step = last_em_step(X, fit, tol=1e-9, **kwargs)
    weights, means, covariances = em_step(X, fit.weights, fit.means, fit.covariances, 1e-2)
    bound = 2.0 * step + 1e-12
    np.testing.assert_allclose(weights, fit.weights, rtol=0, atol=bound)
    np.testing.assert_allclose(means, fit.means, rtol=0, atol=bound)
    np.testing.assert_allclose(covariances, fit.covariances, rtol=0, atol=bound)
    # Without reg_covar the step is off by reg_covar on the diagonal, far beyond that bound.
    assert step < 1e-4
    _, _, unregularised = em_step(X, fit.weights, fit.means, fit.covariances, 0.0)
    assert np.abs(unregularised - fit.covariances).max() > 0.5e-2


def test_em_log_likelihood_is_that_of_the_returned_parameters_and_never_decreases():
    X = overlapping_data(6)
    history = [
        GaussianMixture.fit(X, 4, max_iter=n, tol=1e-12, seed=1).log_likelihood
        for n in range(1, 16)
    ]
    assert np.all(np.diff(history) >= -1e-12)  # EM's monotonicity, up to round-off on O(1)
    fit = GaussianMixture.fit(X, 4, max_iter=15, tol=1e-12, seed=1)
    # The same sum of log densities, summed in another order: round-off only.
    expected = np.mean(fit.log_density(X))
    assert fit.log_likelihood == pytest.approx(expected, rel=1e-13, abs=1e-13)
    assert not fit.converged and fit.n_iter == 15


# -------------------------------------------------------------------- far away


@pytest.mark.parametrize("distance", [1e3, 1e6, 1e100])
def test_far_query_tends_to_the_component_of_largest_log_density(distance):
    rng = np.random.default_rng(3)
    mixture = random_mixture(rng, 4, 7)
    input_indices = [0, 1, 2]
    direction = rng.normal(size=3)
    queries = mixture.means[:, input_indices].mean(axis=0) + distance * np.stack(
        [direction, -direction, np.array([1.0, 0.0, 0.0]), np.array([0.0, -1.0, 1.0])]
    ) / np.linalg.norm(direction)
    conditioner = mixture.conditioner(input_indices)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        mean, covariance = mixture.condition(input_indices, queries)
        per_tick = [conditioner.one(query) for query in queries]  # 1e100: beyond fast_limit
    assert np.all(np.isfinite(mean)) and np.all(np.isfinite(covariance))
    for m, query in enumerate(queries):
        np.linalg.cholesky(covariance[m])  # SPD
        if distance <= 1e6:  # scipy's own log densities are exact here; not at 1e100
            k = int(np.argmax(input_log_densities(mixture, input_indices, query)))
        else:
            k = int(
                np.argmin(
                    [
                        (query - mu[input_indices])
                        @ np.linalg.solve(
                            sigma[np.ix_(input_indices, input_indices)], query - mu[input_indices]
                        )
                        / distance**2
                        for mu, sigma in zip(mixture.means, mixture.covariances, strict=True)
                    ]
                )
            )
        expected_mean, expected_covariance = component_conditional(mixture, k, input_indices, query)
        # The mean is ~distance: its round-off is relative to that, not to each entry.
        for got_mean, got_covariance in ((mean[m], covariance[m]), per_tick[m]):
            assert_close(got_mean, expected_mean, rtol=1e-9)
            assert_close(got_covariance, expected_covariance, rtol=1e-9)


@pytest.mark.parametrize("distance", [1e3, 1e6])
def test_far_query_matches_gmr_package(distance):
    """gmr's conditional mixture (its priors h_k and component conditionals) is the oracle.
    Its ``to_mvn`` covariance is not: it evaluates sum_k h_k (Sigma_k + mu_k mu_k^T) - mu mu^T
    literally, which loses |mu|^2 eps (~1e-4 at 1e6) to cancellation."""
    rng = np.random.default_rng(4)
    mixture = random_mixture(rng, 3, 5)
    query = np.array([distance, -0.5 * distance])
    expected = as_gmr(mixture).condition([1, 3], query)
    k = int(np.argmax(expected.priors))
    assert expected.priors[k] == 1.0  # far away, gmr's responsibilities are one-hot too
    for mean, covariance in (
        mixture.condition([1, 3], query),
        mixture.conditioner([1, 3]).one(query),
    ):
        assert_close(mean, expected.priors @ expected.means, rtol=1e-9)
        assert_close(covariance, expected.covariances[k], rtol=1e-9)


@pytest.mark.parametrize("distance", [1e3, 1e6])
def test_policy_far_from_the_data_gives_finite_stabilising_gains(policy, demos, distance):
    hand = demos[0][0][120]
    queries = hand + distance * np.array([[-1.0, 0, 0], [0, 1.0, 0], [0, 0, -1.0], [1, 1, 1]])
    A, B = double_integrator()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        batch = policy(queries)
        singles = [policy(query) for query in queries]  # the per-tick path
    for command in (batch, *singles):
        for field in ("x_des", "xd_des", "K_P", "K_V", "variance", "energy"):
            assert np.all(np.isfinite(getattr(command, field))), field
        assert np.all(command.variance > 0.0)
    for m in range(len(batch)):
        for command in (batch[m], singles[m]):
            K = np.hstack([command.K_P, command.K_V])
            assert np.all(np.linalg.eigvals(A - B @ K).real < 0.0)


# ------------------------------------------------------------------------- policy


def test_policy_returns_impedance_commands_of_the_right_shapes(policy, demos):
    hands = demos[0][1][[10, 60, 110, 190]]
    single = policy(hands[0])
    assert isinstance(single, ImpedanceCommand)
    assert single.x_des.shape == (3,) and single.xd_des.shape == (3,)
    assert single.K_P.shape == (3, 3) and single.K_V.shape == (3, 3)
    assert single.variance.shape == (6,) and single.energy.shape == (3,)
    batch = policy(hands)
    assert len(batch) == 4
    assert batch.K_P.shape == (4, 3, 3) and batch.variance.shape == (4, 6)
    assert batch.energy.shape == (4, 3)


def per_tick_queries(demos) -> np.ndarray:
    """Every 7th demonstrated hand position, and some at 0.1 m, 0.5 m, 1 km and 1e120 m from
    them (the last beyond the per-tick GMR's ``fast_limit``, so handed to the scaled path)."""
    hands = np.concatenate(demos[0])[::7]
    away = hands[::10] + np.array([[0.1, 0.0, 0.0], [0.0, -0.5, 0.0], [1e3, 1e3, 0.0]])[:, None]
    return np.vstack([hands, *away, [[1e120, -1e120, 1e120]]])


def test_per_tick_path_equals_the_checked_path(policy, demos):
    """One query (D_in,) takes the per-tick path (Conditioner.one, LAPACK's eigensolver,
    LQRSolver.gains); the same query as a batch of one takes the checked path
    (GaussianMixture.condition, numpy's eigh, lqr_gains). Measured apart by ~1e-13 (GMR) and
    ~1e-11 (gains, the Riccati equation's conditioning times that): 1e-9 and 1e-8 leave
    room for another CPU, while a wrong formula or a stale R is off by far more."""
    queries = per_tick_queries(demos)
    assert queries.shape[0] > 100
    for query in queries:
        one, checked = policy(query), policy(query[None])[0]
        for field in ("x_des", "xd_des", "variance", "energy"):
            assert_close(getattr(one, field), getattr(checked, field), rtol=1e-9)
        for field in ("K_P", "K_V"):
            assert_close(getattr(one, field), getattr(checked, field), rtol=1e-8)


def test_per_tick_gmr_matches_gmr_package(policy, demos):
    """The per-tick GMR against the gmr package at demonstrated hand positions and 0.1 m
    from them (gmr's literal covariance formula is exact enough there: |mu|^2 eps ~ 1e-16)."""
    reference = as_gmr(policy.gmm)
    conditioner = policy.gmm.conditioner(policy.input_indices)
    assert isinstance(conditioner, Conditioner)
    hands = np.concatenate(demos[0])[::23]
    for query in np.vstack([hands, hands + np.array([0.1, 0.0, 0.0])]):
        expected = reference.condition(policy.input_indices, query).to_mvn()
        mean, covariance = conditioner.one(query)
        assert_close(mean, expected.mean, rtol=1e-9)
        assert_close(covariance, expected.covariance, rtol=1e-9)
        command = policy(query)
        assert_close(np.concatenate([command.x_des, command.xd_des]), expected.mean, rtol=1e-9)
        assert_close(command.variance, np.diag(expected.covariance), rtol=1e-9)


def test_policy_tracks_the_demonstrations(policy, demos):
    """At demonstrated hand positions the GMR mean is close to the demonstrated EE state."""
    hands, positions, velocities = demos
    command = policy(hands[2])
    assert np.max(np.abs(command.x_des - positions[2])) < 0.03  # [m]
    rms_velocity_error = np.sqrt(np.mean((command.xd_des - velocities[2]) ** 2))
    # Four components summarise bell-shaped speed profiles coarsely: the mean explains
    # most, not all, of the demonstrated velocity.
    assert rms_velocity_error < 0.5 * np.sqrt(np.mean(velocities[2] ** 2))


def test_policy_gains_are_the_riccati_gains_of_the_inverse_covariance(policy, demos):
    for hand in demos[0][3][[5, 70, 130, 180]]:
        command = policy(hand)
        _, sigma = policy.gmm.condition(policy.input_indices, hand)
        Q = np.linalg.inv(sigma)
        K_P, K_V = riccati_gains(0.5 * (Q + Q.T), policy.R)
        np.testing.assert_allclose(command.K_P, K_P, rtol=1e-8, atol=1e-8 * np.abs(K_P).max())
        np.testing.assert_allclose(command.K_V, K_V, rtol=1e-8, atol=1e-8 * np.abs(K_V).max())
        # Variances from reg_covar (1e-6) to ~1e-2, by the per-tick and the checked GMR.
        assert_close(command.variance, np.diag(sigma), rtol=1e-9)
        Q_policy, R_policy = policy.penalties(hand)
        np.testing.assert_allclose(Q_policy, Q, rtol=1e-8, atol=1e-8 * np.abs(Q).max())
        assert np.array_equal(R_policy, policy.R)


def test_default_R_is_the_mean_effort_rule(policy, demos):
    velocities = np.concatenate(demos[2])
    mean_energy = np.mean(velocities**2, axis=0) + 1e-4
    # The off-diagonal zeros are exact on both sides; the diagonal is >= 0.1 / max energy.
    np.testing.assert_allclose(policy.R, np.diag(0.1 / mean_energy), rtol=1e-12, atol=0)
    # energy >= lambda_E = 1e-4 on every axis: relative alone is safe.
    np.testing.assert_allclose(policy(demos[0][0][0]).energy, mean_energy, rtol=1e-12)


def test_given_R_is_used_and_fit_overrides_the_constructor(demos):
    R_constructor = np.diag([2.0, 3.0, 4.0])
    R_fit = np.array([[1.0, 0.2, 0.0], [0.2, 1.0, 0.1], [0.0, 0.1, 2.0]])
    policy = GMRPolicy(R=R_constructor, lambda_R=0.5).fit(*demos, seed=0)
    np.testing.assert_array_equal(policy.R, R_constructor)
    np.testing.assert_allclose(policy(demos[0][0][50]).energy, 0.5 / np.diag(R_constructor))
    policy = GMRPolicy(R=R_constructor).fit(*demos, seed=0, R=R_fit)
    np.testing.assert_array_equal(policy.R, R_fit)
    hand = demos[0][0][50]
    _, sigma = policy.gmm.condition(policy.input_indices, hand)
    K_P, _ = riccati_gains(np.linalg.inv(sigma), R_fit)
    np.testing.assert_allclose(policy(hand).K_P, K_P, rtol=1e-8, atol=1e-8 * np.abs(K_P).max())


@pytest.mark.parametrize("sample", [60, 100, 150])  # mid-lift, pause, mid-carry
def test_stiffness_stays_high_away_from_the_data(policy, demos, sample):
    """Fig. 7, green: GMR's stiffness along x2 at 0.1, 0.2 and 0.5 m from a demonstrated hand
    position along -x1 is as high as on the data (the covariance models variability, so it
    tends to the conditional covariance of one component instead of growing)."""
    hand = demos[0][0][sample]
    points = hand - np.outer([0.0, 0.1, 0.2, 0.5], [1.0, 0.0, 0.0])
    command = policy(points)
    k_x2 = command.K_P[:, 1, 1]
    assert np.max(k_x2[1:]) <= 2.0 * np.min(k_x2[1:])
    assert np.min(k_x2[1:]) >= 0.5 * k_x2[0]
    # At 0.5 m the responsibility is essentially on one component, the one of largest log
    # density, and Sigma is that component's conditional covariance.
    inputs = policy.input_indices
    k = int(np.argmax(input_log_densities(policy.gmm, inputs, points[3])))
    _, expected = component_conditional(policy.gmm, k, inputs, points[3])
    _, sigma = policy.predict(points[3])
    # 1e-6: the other components' responsibility at 0.5 m, not round-off.
    assert_close(sigma, expected, rtol=1e-6)


# ---------------------------------------------------------------------- bad input


def test_bad_data_is_rejected_naming_the_field(demos):
    hands, positions, velocities = (list(d) for d in demos)
    with pytest.raises(InputError, match=r"^positions\[1\]: contains 1 NaN"):
        bad = positions[1].copy()
        bad[7, 2] = np.nan
        GMRPolicy().fit(hands, [positions[0], bad, *positions[2:]], velocities)
    with pytest.raises(InputError, match=r"^velocities\[0\]: length 199 differs"):
        GMRPolicy().fit(hands, positions, [velocities[0][:-1], *velocities[1:]])
    with pytest.raises(InputError, match=r"^velocities: expected a list of 5"):
        GMRPolicy().fit(hands, positions, velocities[:4])
    with pytest.raises(InputError, match=r"^inputs: 3 samples in total, fewer than n_comp"):
        GMRPolicy().fit(hands[0][:3], positions[0][:3], velocities[0][:3], n_components=4)
    with pytest.raises(InputError, match=r"^X: 3 samples, fewer than n_components = 4"):
        GaussianMixture.fit(np.zeros((3, 2)), 4)
    with pytest.raises(InputError, match=r"^X: contains 1 NaN"):
        GaussianMixture.fit(np.array([[0.0, 1.0], [np.nan, 2.0], [1.0, 1.0]]), 2)
    with pytest.raises(InputError, match=r"^X: fewer than n_components = 3 distinct"):
        GaussianMixture.fit(np.ones((10, 2)), 3, seed=0)


def test_bad_query_is_rejected_naming_the_field(policy):
    with pytest.raises(InputError, match=r"^query: expected 3 input values per query, got 4"):
        policy(np.zeros(4))
    with pytest.raises(InputError, match=r"^query: contains 1 NaN"):
        policy(np.array([0.9, np.nan, 0.0]))
    with pytest.raises(InputError, match=r"^x_in: expected 3 values per query"):
        policy.gmm.condition([0, 1, 2], np.zeros((2, 2)))
    with pytest.raises(InputError, match=r"^input_indices: each index must lie in \[0, 9\)"):
        policy.gmm.condition([0, 9], np.zeros(2))
    with pytest.raises(InputError, match=r"^x_in: the batch of queries is empty"):
        policy.gmm.condition([0, 1, 2], np.zeros((0, 3)))
    with pytest.raises(NotFittedError):
        GMRPolicy()(np.zeros(3))
    with pytest.raises(InputError, match=r"^x_in: contains 1 NaN"):
        policy.gmm.conditioner([0, 1, 2]).one(np.array([0.9, np.nan, 0.0]))


def test_overflowing_query_is_an_error_not_a_nan():
    mixture = GaussianMixture(
        np.array([1.0]), np.zeros((1, 2)), np.array([[[1.0, 2.0], [2.0, 5.0]]])
    )
    with np.errstate(all="ignore"), pytest.raises(InputError, match=r"^x_in: query 0 .* overflows"):
        mixture.condition([0], np.array([1.7e308]))
    with np.errstate(all="ignore"), pytest.raises(InputError, match=r"^x_in: query 0 .* overflows"):
        mixture.conditioner([0]).one(np.array([1.7e308]))


@pytest.mark.parametrize(
    ("R", "error", "message"),
    [
        (np.diag([1.0, -1.0, 1.0]), NotSPDError, r"^R: not positive definite"),
        (np.array([[1.0, 0.5, 0], [0, 1.0, 0], [0, 0, 1.0]]), NotSPDError, r"^R: not symmetric"),
        (np.eye(2), InputError, r"^R: expected shape \(3, 3\)"),
    ],
)
def test_bad_R_is_rejected(demos, R, error, message):
    with pytest.raises(error, match=message):
        GMRPolicy(R=R)
    with pytest.raises(error, match=message):
        GMRPolicy().fit(*demos, R=R)


def test_mixture_is_immutable_and_leaves_the_callers_arrays_alone():
    weights, means, covariances = (
        np.array([0.25, 0.75]),
        np.zeros((2, 2)),
        np.stack([np.eye(2)] * 2),
    )
    mixture = GaussianMixture(weights, means, covariances)
    means[0, 0] = 1.0  # the caller's array stays writeable, and the mixture keeps its copy
    assert mixture.means[0, 0] == 0.0
    with pytest.raises(ValueError, match="read-only"):
        mixture.means[0, 0] = 2.0


def test_bad_mixture_parameters_are_rejected():
    good = {"weights": np.array([0.5, 0.5]), "means": np.zeros((2, 2))}
    with pytest.raises(InputError, match=r"^covariances\[1\]: not positive definite"):
        GaussianMixture(covariances=np.array([np.eye(2), -np.eye(2)]), **good)
    with pytest.raises(InputError, match=r"^weights: must sum to 1"):
        GaussianMixture(np.array([0.5, 0.6]), np.zeros((2, 2)), np.array([np.eye(2)] * 2))
