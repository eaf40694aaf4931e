"""LQR gains against scipy's Riccati solvers, closed-loop theory and a simulated rollout."""

import numpy as np
import pytest
import scipy.linalg
from scipy.integrate import solve_ivp

from wam_mic import InputError, NotSPDError, lqr_gains, solve_lqr
from wam_mic.gains import double_integrator, lqr_gains_diagonal
from wam_mic.gains import lqr as lqr_module
from wam_mic.gains.lqr import LQRSolver


def _random_spd(rng, n):
    A = rng.normal(size=(n, n))
    return A @ A.T + n * 0.1 * np.eye(n)


def _random_diag(rng, n):
    return np.diag(10.0 ** rng.uniform(-3, 3, n))


def _scipy_gains(Q, R):
    A, B = double_integrator()
    P = scipy.linalg.solve_continuous_are(A, B, Q, R)
    K = np.linalg.solve(R, B.T @ P)
    return K[:, :3], K[:, 3:], P


def _rel_err(a, b):
    return np.max(np.abs(a - b)) / np.max(np.abs(b))


@pytest.mark.parametrize("seed", range(10))
@pytest.mark.parametrize("kind", ["diagonal", "full"])
def test_gains_equal_scipy_care(seed, kind):
    rng = np.random.default_rng(seed)
    make = _random_diag if kind == "diagonal" else _random_spd
    Q, R = make(rng, 6), make(rng, 3)
    K_P, K_V = lqr_gains(Q, R)
    K_P_ref, K_V_ref, P_ref = _scipy_gains(Q, R)
    assert _rel_err(K_P, K_P_ref) < 1e-9
    assert _rel_err(K_V, K_V_ref) < 1e-9
    assert _rel_err(solve_lqr(Q, R).P, P_ref) < 1e-9
    A, B = double_integrator()
    closed_loop = A - B @ np.hstack([K_P, K_V])
    assert np.all(np.linalg.eigvals(closed_loop).real < 0.0)


def test_rollout_cost_equals_x0_P_x0():
    rng = np.random.default_rng(11)
    Q, R = _random_spd(rng, 6), _random_spd(rng, 3)
    solution = solve_lqr(Q, R)
    K = np.hstack([solution.K_P, solution.K_V])
    A, B = double_integrator()
    x0 = rng.normal(size=6)

    def rhs(_, z):
        x = z[:6]
        u = -K @ x  # u = [K_P K_V](xi_des - xi) with xi_des = 0
        return np.concatenate([A @ x + B @ u, [x @ Q @ x + u @ R @ u]])

    slowest = np.min(-np.linalg.eigvals(A - B @ K).real)
    horizon = 40.0 / slowest
    sol = solve_ivp(rhs, (0.0, horizon), np.concatenate([x0, [0.0]]), rtol=1e-11, atol=1e-13)
    assert np.linalg.norm(sol.y[:6, -1]) < 1e-8 * np.linalg.norm(x0)
    assert sol.y[6, -1] == pytest.approx(x0 @ solution.P @ x0, rel=1e-7)


def test_vectorised_closed_form_equals_scalar_solutions():
    rng = np.random.default_rng(5)
    q_pos, q_vel, r = (10.0 ** rng.uniform(-2, 4, (50, 3)) for _ in range(3))
    k_P, k_V = lqr_gains_diagonal(q_pos, q_vel, r)
    assert k_P.shape == k_V.shape == (50, 3)
    for t in range(0, 50, 7):
        Q = np.diag(np.concatenate([q_pos[t], q_vel[t]]))
        K_P_ref, K_V_ref, _ = _scipy_gains(Q, np.diag(r[t]))
        np.testing.assert_allclose(k_P[t], np.diag(K_P_ref), rtol=1e-9)
        np.testing.assert_allclose(k_V[t], np.diag(K_V_ref), rtol=1e-9)


@pytest.mark.parametrize(
    ("Q", "R", "error", "match"),
    [
        (np.diag([1, 1, 1, 1, 1, -1.0]), np.eye(3), NotSPDError, "Q: not positive definite"),
        (np.eye(6), np.zeros((3, 3)), NotSPDError, "R: not positive definite"),
        (np.eye(6) + np.triu(np.ones((6, 6)), 1), np.eye(3), NotSPDError, "Q: not symmetric"),
        (np.eye(5), np.eye(3), InputError, r"Q: expected shape \(6, 6\)"),
        (np.eye(6), np.full((3, 3), np.nan), InputError, "R: contains"),
        # finite, valid penalties whose gains pass float64: an error, not inf
        (1e200 * np.eye(6), 1e-200 * np.eye(3), InputError, "the gains overflow float64"),
    ],
)
def test_bad_penalties_are_errors_not_nan(Q, R, error, match):
    with pytest.raises(error, match=match):
        lqr_gains(Q, R)


def test_diagonal_closed_form_rejects_non_positive_penalties():
    with pytest.raises(NotSPDError, match="r: every diagonal"):
        lqr_gains_diagonal(np.ones(3), np.ones(3), np.array([1.0, 0.0, 1.0]))
    with pytest.raises(InputError, match="the gains overflow float64"):
        lqr_gains_diagonal(np.full(3, 1e300), np.full(3, 1e300), np.full(3, 1e-300))


@pytest.mark.parametrize("seed", range(20))
def test_general_solution_equals_scipy_over_wide_scales(seed):
    """The Hamiltonian-subspace solver against scipy's Schur method, Q and R over 10 decades."""
    rng = np.random.default_rng(100 + seed)
    Q = _random_spd(rng, 6) * 10.0 ** rng.uniform(-3, 7)
    R = _random_spd(rng, 3) * 10.0 ** rng.uniform(-2, 4)
    K_P, K_V = lqr_gains(Q, R)
    K_P_ref, K_V_ref, _ = _scipy_gains(Q, R)
    assert _rel_err(np.hstack([K_P, K_V]), np.hstack([K_P_ref, K_V_ref])) < 1e-8


def _ill_conditioned_spd(rng, n, decades):
    """A random SPD matrix with eigenvalues spread log-uniformly over ``decades``, like the
    GMR baseline's ``Q = Sigma^-1`` (variances from 1e-6 m^2 to 1e-1 m^2)."""
    V = np.linalg.qr(rng.normal(size=(n, n)))[0]
    Q = (V * 10.0 ** rng.uniform(0, decades, n)) @ V.T
    return 0.5 * (Q + Q.T)


@pytest.mark.parametrize("seed", range(20))
def test_solver_for_a_fixed_R_equals_scipy(seed):
    """LQRSolver (the path of the GMR policy's every tick, and of solve_lqr) against scipy's
    QZ method. Both are backward stable; on these penalties they agree to ~1e-11, and 1e-8
    leaves room for another LAPACK or CPU without hiding a lost digit group (an unbalanced
    Hamiltonian loses ~1e-8 at Q ~ 1e6)."""
    rng = np.random.default_rng(200 + seed)
    R = _random_spd(rng, 3) * 10.0 ** rng.uniform(-2, 4)
    solver = LQRSolver(R)
    for Q in (_random_spd(rng, 6) * 10.0 ** rng.uniform(-3, 7), _ill_conditioned_spd(rng, 6, 6)):
        K_P_ref, K_V_ref, P_ref = _scipy_gains(Q, R)
        K_P, K_V = solver.gains(Q)
        assert _rel_err(np.hstack([K_P, K_V]), np.hstack([K_P_ref, K_V_ref])) < 1e-8
        solution = solver.solve(Q)
        assert _rel_err(solution.P, P_ref) < 1e-8
        np.testing.assert_array_equal(
            np.hstack([solution.K_P, solution.K_V]), np.hstack([K_P, K_V])
        )


def test_solver_falls_back_to_scipy_when_the_schur_ordering_fails(monkeypatch):
    """If the ordered Schur form does not give six stable eigenvalues, scipy's solver answers."""
    rng = np.random.default_rng(3)
    Q, R = _random_spd(rng, 6), _random_spd(rng, 3)
    monkeypatch.setattr(lqr_module, "_stable", lambda real, imag: False)
    calls = []
    care = scipy.linalg.solve_continuous_are

    def counted(*args):
        calls.append(args)
        return care(*args)

    monkeypatch.setattr(scipy.linalg, "solve_continuous_are", counted)
    K_P, K_V = LQRSolver(R).gains(Q)
    assert len(calls) == 1
    K_P_ref, K_V_ref, _ = _scipy_gains(Q, R)
    assert _rel_err(np.hstack([K_P, K_V]), np.hstack([K_P_ref, K_V_ref])) < 1e-9


def test_solver_checks_R_once():
    with pytest.raises(NotSPDError, match="R: not positive definite"):
        LQRSolver(np.diag([1.0, -1.0, 1.0]))
