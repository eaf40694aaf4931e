"""UncertaintyAwarePolicy against an independent chain: sklearn GP, Eq. (9)-(11), scipy CARE."""

import warnings

import numpy as np
import pytest
import scipy.linalg
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF
from sklearn.gaussian_process.kernels import ConstantKernel as C

from wam_mic import ImpedanceCommand, InputError, NotFittedError
from wam_mic.gains import double_integrator
from wam_mic.policy import UncertaintyAwareParameters, UncertaintyAwarePolicy
from wam_mic.policy.uncertainty_aware import command_of_prediction, reference_command


@pytest.fixture(scope="module")
def demo():
    rng = np.random.default_rng(0)
    t = np.linspace(0.0, 4.0, 120)
    hand = np.stack([0.9 + 0.01 * np.sin(t), 0.15 * t - 0.3, -0.2 + 0.05 * np.cos(2 * t)], 1)
    x = hand + [-0.35, 0.0, 0.0] + 1e-3 * rng.normal(size=hand.shape)
    xd = np.gradient(x, t, axis=0)
    return hand, x, xd


def _oracle_gains(hand, x, xd, query, p):
    """sklearn's GP (zero mean on centred positions) -> Q, R -> scipy's Riccati solution."""
    kernel = C(p.signal_variance, "fixed") * RBF(p.length_scale / np.sqrt(2), "fixed")
    centroid = np.concatenate([x.mean(axis=0), np.zeros(3)])
    gp = GaussianProcessRegressor(kernel, alpha=p.noise_variance, optimizer=None)
    gp.fit(hand, np.hstack([x, xd]) - centroid)
    mean, std = gp.predict(query[None], return_std=True)
    mean, variance = mean[0] + centroid, np.broadcast_to(std[0] ** 2, (6,))
    Q = np.diag(1.0 / variance)  # Eq. (9)
    E = np.diag(mean[3:] ** 2) + p.lambda_E * np.eye(3)
    R = p.lambda_R * np.linalg.inv(E)  # Eq. (11)
    A, B = double_integrator()
    P = scipy.linalg.solve_continuous_are(A, B, Q, R)
    K = np.linalg.solve(R, B.T @ P)
    return mean, variance, K[:, :3], K[:, 3:]


def test_command_follows_equations_6_to_11(demo):
    hand, x, xd = demo
    policy = UncertaintyAwarePolicy().fit(hand, x, xd)
    rng = np.random.default_rng(1)
    queries = np.vstack([hand[::17], hand[5] + rng.normal(0, 0.05, (5, 3))])
    for query in queries:
        command = policy(query)
        assert isinstance(command, ImpedanceCommand)
        mean, variance, K_P, K_V = _oracle_gains(hand, x, xd, query, policy.parameters)
        np.testing.assert_allclose(command.x_des, mean[:3], atol=1e-9)
        np.testing.assert_allclose(command.xd_des, mean[3:], atol=1e-9)
        np.testing.assert_allclose(command.variance, variance, rtol=1e-7, atol=1e-12)
        np.testing.assert_allclose(command.K_P, K_P, rtol=1e-7)
        np.testing.assert_allclose(command.K_V, K_V, rtol=1e-7)
        np.testing.assert_allclose(command.energy, mean[3:] ** 2 + 1e-4, rtol=1e-9)


def test_gains_kernel_equals_its_numpy_reference_and_scipy_care():
    """The compiled gains (command_of_prediction, the 1 kHz path) are the optimisation of
    reference_command, Eq. (9)-(11) in NumPy: the same IEEE operations in the same order, so
    bit for bit on random predictions; and both are the Riccati solution of scipy."""
    rng = np.random.default_rng(3)
    A, B = double_integrator()
    for _ in range(100):
        mean = rng.normal(0.0, 0.5, 6)
        variance, lambda_E, lambda_R = 10 ** rng.uniform([-8, -6, -4], [0, -1, 1])
        fast = command_of_prediction(mean, variance, lambda_E, lambda_R)
        reference = reference_command(mean, np.full(6, variance), lambda_E, lambda_R)
        for name in ("x_des", "xd_des", "K_P", "K_V", "variance", "energy"):
            np.testing.assert_array_equal(getattr(fast, name), getattr(reference, name))
        R = np.diag(lambda_R / (mean[3:] ** 2 + lambda_E))  # Eq. (11)
        P = scipy.linalg.solve_continuous_are(A, B, np.eye(6) / variance, R)
        K = np.linalg.solve(R, B.T @ P)
        # scipy's QZ solution: measured within 5e-11 of the largest gain over 300 draws;
        # off the diagonal, zero to that absolute tolerance.
        np.testing.assert_allclose(fast.K_P, K[:, :3], rtol=0, atol=1e-9 * fast.K_P.max())
        np.testing.assert_allclose(fast.K_V, K[:, 3:], rtol=0, atol=1e-9 * fast.K_V.max())


def test_batch_equals_single_queries(demo):
    hand, x, xd = demo
    policy = UncertaintyAwarePolicy().fit(hand, x, xd)
    batch = policy(hand[::10])
    assert batch.K_P.shape == (len(hand[::10]), 3, 3)
    assert batch.variance.shape == (len(hand[::10]), 6)
    for i, query in enumerate(hand[::10]):
        single = policy(query)
        for name in ("x_des", "xd_des", "K_P", "K_V", "variance", "energy"):
            # Batched and single queries take different BLAS kernels (matrix-matrix against
            # matrix-vector), whose sums round differently on different CPUs: a few ulps of
            # values of order 1 (m, m/s, N/m), so atol 1e-12 for entries near zero (x_des
            # components of 1e-4 m, off-diagonal gains) and rtol 1e-12 for the rest.
            np.testing.assert_allclose(
                getattr(batch[i], name), getattr(single, name), rtol=1e-12, atol=1e-12
            )
    penalties_Q, penalties_R = policy.penalties(hand[3])
    np.testing.assert_allclose(np.diag(penalties_Q), 1.0 / policy(hand[3]).variance, rtol=1e-12)
    np.testing.assert_allclose(np.diag(penalties_R), 0.1 / policy(hand[3]).energy, rtol=1e-12)


def test_far_field_is_the_prior_on_impedance(demo):
    """Sec. III-B/C: far away, Q -> I / signal_variance and E -> lambda_E I."""
    hand, x, xd = demo
    p = UncertaintyAwareParameters(signal_variance=0.2, lambda_R=0.05, lambda_E=1e-3)
    policy = UncertaintyAwarePolicy(p).fit(hand, x, xd)
    command = policy(np.array([10.0, -10.0, 10.0]))
    q, r = 1.0 / p.signal_variance, p.lambda_R / p.lambda_E
    k_P = np.sqrt(q / r)
    k_V = np.sqrt(q / r + 2.0 * k_P)
    np.testing.assert_allclose(np.diag(command.K_P), k_P, rtol=1e-12)
    np.testing.assert_allclose(np.diag(command.K_V), k_V, rtol=1e-12)
    np.testing.assert_allclose(np.stack(policy.far_field_gains()), [[k_P] * 3, [k_V] * 3])
    # Default prior mean: the demonstrated centroid, at rest.
    np.testing.assert_allclose(command.x_des, x.mean(axis=0), atol=1e-12)
    np.testing.assert_allclose(command.xd_des, 0.0, atol=1e-12)


def test_zero_prior_mean_returns_to_the_origin(demo):
    hand, x, xd = demo
    policy = UncertaintyAwarePolicy(mean="zero").fit(hand, x, xd)
    np.testing.assert_allclose(policy(np.array([10.0, 10.0, 10.0])).x_des, 0.0, atol=1e-12)


def test_gains_grow_with_demonstrated_energy(demo):
    """Eq. (11): the axis that moved most is the stiffest (minimal intervention)."""
    hand, x, xd = demo
    policy = UncertaintyAwarePolicy().fit(hand, x, xd)
    command = policy(hand[60])
    moving_axis = int(np.argmax(np.abs(command.xd_des)))
    assert moving_axis == int(np.argmax(np.diag(command.K_P)))


def test_optimised_fit_is_reported(demo):
    hand, x, xd = demo
    policy = UncertaintyAwarePolicy().fit(hand, x, xd, optimize=True)
    assert policy.fit_result.optimized
    assert policy.fit_result.log_marginal_likelihood >= (
        UncertaintyAwarePolicy().fit(hand, x, xd).fit_result.log_marginal_likelihood
    )


def test_bad_input(demo):
    hand, x, xd = demo
    with pytest.raises(NotFittedError):
        UncertaintyAwarePolicy()(hand[0])
    with pytest.raises(InputError, match="positions: length"):
        UncertaintyAwarePolicy().fit(hand, x[:-1], xd)
    with pytest.raises(InputError, match=r"velocities: expected shape \(T, 3\)"):
        UncertaintyAwarePolicy().fit(hand, x, xd[:, :2])
    with pytest.raises(InputError, match="inputs: contains"):
        UncertaintyAwarePolicy().fit(np.where(hand > 0.9, np.nan, hand), x, xd)
    for n in (0, 1):  # no centroid of nothing: the same line as one sample's
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # not a NumPy "mean of empty slice" first
            with pytest.raises(InputError, match=f"inputs: need at least 2 samples, got {n}$"):
                UncertaintyAwarePolicy().fit(hand[:n], x[:n], xd[:n])
    with pytest.raises(InputError, match="lambda_R"):
        UncertaintyAwarePolicy(lambda_R=-1.0)
    with pytest.raises(InputError, match="mean"):
        UncertaintyAwarePolicy(mean="median")
    with pytest.raises(InputError, match="input dimension 3"):
        UncertaintyAwarePolicy().fit(hand, x, xd)(np.zeros(4))


def test_the_maths_imports_without_mujoco_or_pinocchio():
    """The learning, gains and policy layers work on plain arrays (the architecture's rule)."""
    import subprocess
    import sys

    code = (
        "import sys, wam_mic, wam_mic.experiments.scenario; "
        "assert wam_mic.GaussianProcess and wam_mic.lqr_gains and wam_mic.UncertaintyAwarePolicy; "
        "bad = [m for m in ('mujoco', 'pinocchio', 'dm_control') if m in sys.modules]; "
        "assert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
