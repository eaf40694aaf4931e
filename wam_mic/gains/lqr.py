"""LQR gains for the unit-mass 3-D double integrator, Eq. (1)-(4) of Silvério et al. (2018).

The state is the tracking error ``xi = [x; xd]`` (shape (6,), [m, m/s]) and the command the
acceleration ``u`` (shape (3,), [m/s^2]); the unit mass makes ``u`` a force in [N]. The optimal
feedback ``u = [K_P K_V] (xi_des - xi)`` gives the stiffness ``K_P`` [N/m] and the damping
``K_V`` [N s/m] of a Cartesian impedance controller.

Only the infinite-horizon problem of Eq. (4) is solved: both policies query their gains
point by point and hold no horizon, so the paper's finite-horizon Eq. (3) (a backward Riccati
recursion over known ``Q_t, R_t``) has no caller here. Functions here take and return plain
NumPy arrays.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike
from scipy.linalg import lapack

from wam_mic._validate import finite_array, spd_matrix
from wam_mic.errors import InputError, NotSPDError

N_DOF = 3  # Cartesian translational degrees of freedom, M in the paper
N_STATE = 2 * N_DOF  # position and velocity, N in the paper


class LQRSolution(NamedTuple):
    """An infinite-horizon LQR solution."""

    K_P: np.ndarray
    """Stiffness, shape (3, 3), [N/m] (unit mass: [1/s^2])."""
    K_V: np.ndarray
    """Damping, shape (3, 3), [N s/m] (unit mass: [1/s])."""
    P: np.ndarray
    """Riccati solution, shape (6, 6): the cost-to-go from error ``xi0`` is ``xi0' P xi0``."""


def double_integrator() -> tuple[np.ndarray, np.ndarray]:
    """The continuous unit-mass double integrator ``(A, B)`` of Eq. (1), shapes (6, 6), (6, 3)."""
    eye, zero = np.eye(N_DOF), np.zeros((N_DOF, N_DOF))
    return np.block([[zero, eye], [zero, zero]]), np.vstack([zero, eye])


def _is_diagonal(matrix: np.ndarray) -> bool:
    return not np.any(matrix - np.diag(np.diag(matrix)))


def lqr_gains_diagonal(
    q_pos: ArrayLike, q_vel: ArrayLike, r: ArrayLike, *, validate: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """Closed-form LQR gains for diagonal penalties, per axis and vectorised over any batch.

    For one axis of the double integrator with cost ``q_pos e^2 + q_vel ed^2 + r u^2`` the
    algebraic Riccati equation solves exactly to

        k_P = sqrt(q_pos / r),    k_V = sqrt(q_vel / r + 2 k_P).

    Args:
        q_pos: position penalties, shape (..., 3), > 0 [1/m^2].
        q_vel: velocity penalties, shape (..., 3), > 0 [s^2/m^2].
        r: effort penalties, shape (..., 3), > 0 [s^4/m^2].
        validate: check that the penalties are finite and > 0. ``False`` skips the checks
            for a caller whose penalties are so by construction, such as the
            policy's ``1 / variance`` and ``lambda_R / energy`` in a 1 kHz loop; the result
            is then NaN or inf where they are not.

    Returns:
        ``(k_P, k_V)``: the diagonals of ``K_P`` and ``K_V``, each of the broadcast shape (..., 3).

    Raises:
        NotSPDError: with ``validate``, a penalty that is not > 0.
        InputError: with ``validate``, a penalty that is not finite, or gains that overflow
            float64.
    """
    if not validate:
        k_P = np.sqrt(np.divide(q_pos, r))
        return k_P, np.sqrt(np.divide(q_vel, r) + 2.0 * k_P)
    q_pos, q_vel, r = (
        finite_array(v, name) for v, name in ((q_pos, "q_pos"), (q_vel, "q_vel"), (r, "r"))
    )
    for value, name in ((q_pos, "q_pos"), (q_vel, "q_vel"), (r, "r")):
        if np.any(value <= 0.0):
            raise NotSPDError(
                f"{name}: every diagonal penalty must be > 0 (got min {value.min():.3g})"
            )
    with np.errstate(over="ignore"):
        k_P = np.sqrt(q_pos / r)
        k_V = np.sqrt(q_vel / r + 2.0 * k_P)
    if not (np.all(np.isfinite(k_P)) and np.all(np.isfinite(k_V))):
        raise InputError(
            "q_pos, q_vel, r: the gains overflow float64 (the penalties' ratio q / r passes "
            f"{np.finfo(float).max:.3g})"
        )
    return k_P, k_V


def solve_lqr(Q: ArrayLike, R: ArrayLike) -> LQRSolution:
    """Infinite-horizon continuous LQR of Eq. (4) on the double integrator of Eq. (1).

    Uses the exact per-axis closed form when ``Q`` and ``R`` are both diagonal and the general
    algebraic Riccati solution otherwise (:class:`LQRSolver`: the Hamiltonian's stable
    subspace, checked by its residual, with ``scipy.linalg.solve_continuous_are`` as the
    fallback).

    Args:
        Q: state penalty, shape (6, 6), symmetric positive definite.
        R: effort penalty, shape (3, 3), symmetric positive definite.

    Raises:
        NotSPDError: ``Q`` or ``R`` is not symmetric positive definite.
        InputError: no stabilising solution is found in float64, it does not stabilise
            the closed loop (a failed solve), or the gains overflow float64.
    """
    Q = spd_matrix(Q, "Q", N_STATE)
    R = spd_matrix(R, "R", N_DOF)
    if _is_diagonal(Q) and _is_diagonal(R):
        q, r = np.diag(Q), np.diag(R)
        k_P, k_V = lqr_gains_diagonal(q[:N_DOF], q[N_DOF:], r)
        # P from the same closed form: p12 = sqrt(q_pos r), p22 = sqrt(r (q_vel + 2 p12)),
        # p11 = p12 p22 / r.
        p12 = np.sqrt(q[:N_DOF] * r)
        p22 = r * k_V
        P = np.block([[np.diag(p12 * p22 / r), np.diag(p12)], [np.diag(p12), np.diag(p22)]])
        return LQRSolution(np.diag(k_P), np.diag(k_V), P)
    solution = LQRSolver(R).solve(Q)
    A, B = double_integrator()
    closed_loop = A - B @ np.hstack([solution.K_P, solution.K_V])
    if not np.all(np.linalg.eigvals(closed_loop).real < 0.0):
        raise InputError("Q, R: the Riccati solution does not stabilise the closed loop")
    return solution


def _stable(real: float, imag: float) -> bool:
    """LAPACK ``dgees`` selection: the eigenvalues of negative real part go first."""
    return real < 0.0


class LQRSolver:
    """The general LQR of :func:`solve_lqr` for one fixed ``R`` and any number of ``Q``.

    Everything that depends on ``R`` alone (``R^-1``, the constant blocks of the Hamiltonian)
    is computed once, and :meth:`gains` does not check ``Q``, so that a policy can call it on
    every tick. The Riccati solution is ``P = U2 U1^-1`` from the stable invariant subspace
    ``[U1; U2]`` of the Hamiltonian ``H = [[A, -B R^-1 B'], [-Q, -A']]`` (12x12): LAPACK's
    real Schur form ordered stable-first (``dgees``), after a diagonal balancing of ``H``
    (``dgebal``) without which a ``Q`` of 1e6 loses half the digits. It is accepted when
    exactly six eigenvalues are stable and the Riccati residual is within 1e-10 of its
    largest term; otherwise ``scipy.linalg.solve_continuous_are`` (QZ) is used, and if that
    fails too (closed-loop poles too far apart for float64, from an ``R`` tiny against ``Q``)
    :meth:`gains` raises :class:`~wam_mic.errors.InputError` naming ``Q, R``. Six stable
    eigenvalues of ``H`` are the closed-loop poles, so an accepted ``P`` stabilises.
    """

    def __init__(self, R) -> None:
        R = spd_matrix(R, "R", N_DOF)
        self.R = 0.5 * (R + R.T)
        """The effort penalty, shape (3, 3), symmetric positive definite [s^4/m^2]."""
        R_inv = np.linalg.inv(self.R)
        self._R_inv = 0.5 * (R_inv + R_inv.T)
        A, B = double_integrator()
        self._A_T = A.T.copy()
        self._hamiltonian = np.block(
            [[A, -B @ self._R_inv @ B.T], [np.zeros((N_STATE, N_STATE)), -A.T]]
        )
        for value in (self.R, self._R_inv, self._A_T, self._hamiltonian):
            value.setflags(write=False)

    def gains(self, Q) -> tuple[np.ndarray, np.ndarray]:
        """``(K_P, K_V)``, each (3, 3), for a state penalty ``Q`` (6, 6) that the caller
        guarantees symmetric positive definite (unchecked: use :func:`lqr_gains` otherwise)."""
        K = self._solve(Q)[1]
        return K[:, :N_DOF], K[:, N_DOF:]

    def solve(self, Q) -> LQRSolution:
        """The :class:`LQRSolution` for an unchecked ``Q``, as for :meth:`gains`."""
        P, K = self._solve(Q)
        return LQRSolution(K[:, :N_DOF], K[:, N_DOF:], P)

    def _solve(self, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The stabilising solution ``P`` (6, 6) of ``A'P + PA - P B R^-1 B' P + Q = 0`` and
        the gain ``K = R^-1 B' P`` (3, 6)."""
        H = self._hamiltonian.copy()
        np.negative(Q, out=H[N_STATE:, :N_STATE])
        balanced, _, _, scale, info = lapack.dgebal(H, permute=0, scale=1, overwrite_a=1)
        _, n_stable, _, _, Z, _, info_schur = lapack.dgees(
            _stable, balanced, sort_t=1, overwrite_a=1
        )
        if info == 0 and info_schur == 0 and n_stable == N_STATE:
            U = Z[:, :N_STATE] * scale[:, None]  # H's stable subspace: D Z, D the balancing
            _, _, P_T, info = lapack.dgesv(U[:N_STATE].T, U[N_STATE:].T)  # U1' P' = U2'
            if info == 0:
                P = 0.5 * (P_T + P_T.T)
                K = self._R_inv @ P[N_DOF:]  # B' P is P's velocity rows
                if self._residual_is_small(P, K, Q):
                    return P, K
        A, B = double_integrator()
        try:
            P = scipy.linalg.solve_continuous_are(A, B, Q, self.R)
        except (np.linalg.LinAlgError, ValueError) as exc:
            # Neither method resolves the stable subspace: the closed-loop poles lie too many
            # orders of magnitude apart for float64 (a tiny R against a large Q), or Q is not
            # finite. Bad penalties, so bad input: one line, naming both.
            raise InputError(
                f"Q, R: no stabilising Riccati solution in float64 ({exc}); Q's largest "
                f"entry {np.max(np.abs(Q)):.3g}, R's smallest eigenvalue "
                f"{np.min(np.linalg.eigvalsh(self.R)):.3g}: a larger R (lambda_R) or a "
                "smaller Q resolves it"
            ) from None
        P = 0.5 * (P + P.T)
        return P, self._R_inv @ P[N_DOF:]

    def _residual_is_small(self, P: np.ndarray, K: np.ndarray, Q: np.ndarray) -> bool:
        """Whether the Riccati residual ``A'P + PA - PGP + Q`` (``PGP = P B K``) is within
        ``1e-10 max(|Q|, |PGP|)`` in max norm (False for NaN); at the solution ``A'P + PA =
        PGP - Q`` is no larger than that."""
        PGP = P[:, N_DOF:] @ K
        AtP = self._A_T @ P
        residual = AtP + AtP.T + Q - PGP
        # Q and PGP are positive (semi)definite: their largest entry is their max norm.
        bound = 1e-10 * max(Q.max(), PGP.max())
        return bool(np.abs(residual).max() <= bound)


def lqr_gains(Q, R) -> tuple[np.ndarray, np.ndarray]:
    """Stiffness and damping ``(K_P, K_V)``, each (3, 3), of the infinite-horizon LQR.

    See :func:`solve_lqr` for the arguments; this drops the Riccati matrix.
    """
    solution = solve_lqr(Q, R)
    return solution.K_P, solution.K_V
