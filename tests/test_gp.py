"""GaussianProcess against scikit-learn's GaussianProcessRegressor and the paper's limits."""

import numpy as np
import pytest
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, WhiteKernel
from sklearn.gaussian_process.kernels import ConstantKernel as C

from wam_mic import InputError, NotFittedError
from wam_mic.learning import GaussianProcess
from wam_mic.learning.low_rank import CUTOFF, LowRankPosterior, reference_predict


def _sklearn(length_scale, signal_variance, noise_variance, X, Y):
    # Eq. (5) has no factor 1/2 in the exponent: sklearn's RBF length scale is l / sqrt(2).
    kernel = C(signal_variance, "fixed") * RBF(length_scale / np.sqrt(2.0), "fixed")
    return GaussianProcessRegressor(kernel, alpha=noise_variance, optimizer=None).fit(X, Y)


@pytest.mark.parametrize("seed", range(5))
def test_mean_and_variance_equal_sklearn(seed):
    rng = np.random.default_rng(seed)
    D_in, D_out, T = rng.integers(1, 5), rng.integers(1, 7), rng.integers(5, 80)
    X, Y = rng.normal(size=(T, D_in)), rng.normal(size=(T, D_out))
    l, s2, n2 = rng.uniform(0.3, 2.0), rng.uniform(0.05, 2.0), rng.uniform(1e-4, 1e-1)
    ours = GaussianProcess(l, s2, n2)
    fit = ours.fit(X, Y)
    oracle = _sklearn(l, s2, n2, X, Y)
    queries = rng.normal(size=(17, D_in))
    mean, variance = ours.predict(queries)
    mean_ref, std_ref = oracle.predict(queries, return_std=True)
    mean_ref = mean_ref.reshape(17, D_out)
    std_ref = std_ref.reshape(17, -1)
    assert mean.shape == variance.shape == (17, D_out)
    np.testing.assert_allclose(mean, mean_ref, rtol=0, atol=1e-9)
    np.testing.assert_allclose(variance, np.broadcast_to(std_ref**2, (17, D_out)), atol=1e-9)
    assert fit.log_marginal_likelihood == pytest.approx(oracle.log_marginal_likelihood_value_, 1e-9)
    for q, m_ref, s_ref in zip(queries, mean_ref, std_ref, strict=True):
        m, v = ours.predict(q)
        assert m.shape == v.shape == (D_out,)
        np.testing.assert_allclose(m, m_ref, atol=1e-9)
        np.testing.assert_allclose(v, np.broadcast_to(s_ref**2, (D_out,)), atol=1e-9)


def test_constant_mean_equals_sklearn_on_centred_outputs():
    rng = np.random.default_rng(7)
    X, Y = rng.normal(size=(30, 3)), rng.normal(3.0, 1.0, size=(30, 2))
    ours = GaussianProcess(0.8, 0.5, 1e-2, mean="constant")
    ours.fit(X, Y)
    oracle = _sklearn(0.8, 0.5, 1e-2, X, Y - Y.mean(axis=0))
    queries = rng.normal(size=(9, 3))
    np.testing.assert_allclose(
        ours.predict(queries)[0], oracle.predict(queries) + Y.mean(axis=0), atol=1e-9
    )


def test_optimised_hyperparameters_match_sklearn():
    rng = np.random.default_rng(3)
    X = rng.uniform(-2, 2, size=(60, 2))
    Y = np.sin(2 * X[:, :1]) * np.cos(X[:, 1:]) + 0.05 * rng.normal(size=(60, 1))
    ours = GaussianProcess(1.0, 1.0, 1e-2)
    fit = ours.fit(X, Y, optimize=True)
    kernel = C(1.0, (1e-8, 1e4)) * RBF(1.0 / np.sqrt(2.0), (1e-4 / np.sqrt(2), 1e3 / np.sqrt(2)))
    kernel += WhiteKernel(1e-2, (1e-10, 1e2))
    oracle = GaussianProcessRegressor(kernel, alpha=0.0, n_restarts_optimizer=3, random_state=0)
    oracle.fit(X, Y)
    assert fit.optimized and fit.success
    # Our optimum, evaluated by sklearn's independent likelihood: the same value, and a
    # stationary point of it (the gradient in log-hyperparameters vanishes). Which of two
    # local optimisers ends higher is no theorem; that both stop at one maximum is.
    theta = np.log([fit.signal_variance, fit.length_scale / np.sqrt(2.0), fit.noise_variance])
    lml, gradient = oracle.log_marginal_likelihood(theta, eval_gradient=True)
    assert fit.log_marginal_likelihood == pytest.approx(lml, rel=1e-9, abs=1e-9)
    # L-BFGS-B stops at a projected gradient of about 1e-5 per unit of log-hyperparameter.
    np.testing.assert_allclose(gradient, 0.0, atol=1e-3)
    learned = oracle.kernel_.get_params()
    assert fit.length_scale == pytest.approx(np.sqrt(2) * learned["k1__k2__length_scale"], 1e-3)
    assert fit.signal_variance == pytest.approx(learned["k1__k1__constant_value"], 1e-3)
    assert fit.noise_variance == pytest.approx(learned["k2__noise_level"], 1e-3)
    assert ours.log_marginal_likelihood() == pytest.approx(fit.log_marginal_likelihood)


def test_far_variance_tends_to_signal_variance_and_mean_to_prior():
    rng = np.random.default_rng(1)
    X, Y = rng.normal(size=(40, 3)), rng.normal(size=(40, 2))
    for mean, expected in (("zero", np.zeros(2)), ("constant", Y.mean(axis=0))):
        gp = GaussianProcess(0.1, 0.1, 1e-3, mean=mean)
        gp.fit(X, Y)
        m, v = gp.predict(np.array([50.0, 50.0, 50.0]))
        np.testing.assert_allclose(v, 0.1, rtol=1e-12)
        np.testing.assert_allclose(m, expected, atol=1e-12)


def test_variance_at_training_input_is_below_noise_variance():
    rng = np.random.default_rng(2)
    X, Y = rng.normal(size=(25, 3)), rng.normal(size=(25, 6))
    gp = GaussianProcess(0.1, 0.1, 1e-3)
    gp.fit(X, Y)
    _, variance = gp.predict(X)
    assert np.all(variance < 1e-3)
    assert np.all(variance > 0.0)


def test_duplicated_inputs_still_fit():
    X = np.repeat(np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]]), 50, axis=0)
    Y = np.repeat(np.array([[1.0], [2.0]]), 50, axis=0)
    gp = GaussianProcess(0.1, 0.1, 1e-3)
    gp.fit(X, Y)
    mean, variance = gp.predict(X[0])
    # 50 noisy copies: the posterior variance is close to noise / 50.
    assert variance[0] < 1e-3 / 40
    assert mean[0] == pytest.approx(1.0, abs=1e-2)


@pytest.mark.parametrize(
    ("X", "Y", "field"),
    [
        (np.full((5, 3), np.nan), np.zeros((5, 2)), "X"),
        (np.zeros((5, 3)), np.array([[np.inf, 0]] * 5), "Y"),
        (np.zeros((5, 3)), np.zeros((4, 2)), "lengths differ"),
        (np.zeros((1, 3)), np.zeros((1, 2)), "at least 2"),
        (np.zeros((0, 3)), np.zeros((0, 6)), "X: need at least 2 samples, got 0"),  # no reshape
        (np.zeros(5), np.zeros((5, 2)), "X"),
    ],
)
def test_bad_training_data_names_the_field(X, Y, field):
    with pytest.raises(InputError, match=field):
        GaussianProcess().fit(X, Y)


@pytest.mark.parametrize("name", ["length_scale", "signal_variance", "noise_variance"])
@pytest.mark.parametrize("value", [0.0, -1.0, np.nan, np.inf])
def test_bad_hyperparameters_name_the_field(name, value):
    with pytest.raises(InputError, match=name):
        GaussianProcess(**{name: value})


def test_bad_queries():
    gp = GaussianProcess()
    with pytest.raises(NotFittedError):
        gp.predict(np.zeros(3))
    gp.fit(np.random.default_rng(0).normal(size=(5, 3)), np.zeros((5, 2)))
    with pytest.raises(InputError, match="input dimension 3"):
        gp.predict(np.zeros(2))
    with pytest.raises(InputError, match="query"):
        gp.predict(np.array([0.0, np.nan, 0.0]))
    with pytest.raises(InputError, match="mean"):
        GaussianProcess(mean="linear")


# -- the low-rank query: the compiled kernel against its NumPy reference and scikit-learn ----


def _random_low_rank(seed, tolerance=None):
    """A low-rank posterior of random data, its hyperparameters, and queries near the data,
    on it, beyond every inducing input's cutoff, and one NaN."""
    rng = np.random.default_rng(seed)
    D_in, D_out, T = rng.integers(1, 5), rng.integers(1, 7), rng.integers(20, 120)
    X, Y = rng.uniform(-1.0, 1.0, size=(T, D_in)), rng.normal(size=(T, D_out))
    l, s2, n2 = rng.uniform(0.1, 1.0), rng.uniform(0.05, 2.0), 10 ** rng.uniform(-4, -1)
    tolerance = 10 ** rng.uniform(-13, -6) if tolerance is None else tolerance
    posterior = LowRankPosterior.fit(X, Y, l, s2, n2, tolerance)
    far = np.full(D_in, 1.0 + CUTOFF * l + 0.1)
    nan = np.r_[np.nan, np.zeros(D_in - 1)]
    queries = np.vstack([rng.uniform(-1.2, 1.2, size=(30, D_in)), X[:5] + 1e-3, far, nan])
    return posterior, (X, Y), (l, s2, n2), queries


@pytest.mark.parametrize("seed", range(4))
def test_low_rank_query_equals_its_numpy_reference(seed):
    """The compiled query (wam_mic.learning.low_rank._query) is the optimisation of
    reference_predict: equal within round-off of another summation order, exactly the prior
    beyond the cutoff, NaN for a NaN query."""
    posterior, (_, Y), (l, s2, _), queries = _random_low_rank(seed)
    mean, variance = posterior.predict(queries, l, s2)
    mean_ref, variance_ref = reference_predict(posterior, queries, l, s2)
    # Round-off amplified by the factor's conditioning: measured at most 1.2e-11 max|Y| on
    # the mean and 1.8e-14 s2 on the variance over 200 seeds; about 60x that.
    np.testing.assert_allclose(mean[:-1], mean_ref[:-1], rtol=0, atol=1e-9 * np.abs(Y).max())
    np.testing.assert_allclose(variance[:-1], variance_ref[:-1], rtol=0, atol=1e-12 * s2)
    assert np.all(mean[-2] == 0.0) and variance[-2] == s2  # the prior, exactly
    assert np.all(mean_ref[-2] == 0.0) and variance_ref[-2] == s2
    assert np.all(np.isnan(mean[-1])) and np.isnan(variance[-1])
    assert np.all(np.isnan(mean_ref[-1])) and np.isnan(variance_ref[-1])


@pytest.mark.parametrize("seed", range(2))
def test_low_rank_reference_equals_sklearn(seed):
    """The reference's equations are the GP's (Eq. 6-7) where the factor is near exact."""
    posterior, (X, Y), (l, s2, n2), queries = _random_low_rank(seed, tolerance=1e-13)
    oracle = _sklearn(l, s2, n2, X, Y)
    mean, variance = reference_predict(posterior, queries[:-1], l, s2)
    mean_ref, std_ref = oracle.predict(queries[:-1], return_std=True)
    np.testing.assert_allclose(mean, mean_ref.reshape(mean.shape), rtol=0, atol=1e-6)
    std_ref = std_ref.reshape(len(mean), -1)[:, 0]
    np.testing.assert_allclose(variance, std_ref**2, rtol=0, atol=1e-7 * s2)
