"""The proposed policy: GP desired state, Q from its uncertainty, R from the demonstrated energy."""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from wam_mic._jit import FLOAT, IN_1D, NONE, OUT_1D, OUT_3D, kernel
from wam_mic._validate import finite_array
from wam_mic.errors import InputError, NotFittedError
from wam_mic.gains.lqr import lqr_gains_diagonal
from wam_mic.learning.gp import (
    GaussianProcess,
    GPFitResult,
)
from wam_mic.policy.command import ImpedanceCommand
from wam_mic.policy.parameters import UncertaintyAwareParameters


class UncertaintyAwarePolicy:
    """Uncertainty-aware minimal intervention policy of Silvério et al. (2018), Eq. (6)-(11).

    A GP maps the input (the human hand position, or any ``(D_in,)`` observation) to the
    desired EE state ``[x_des, xd_des]``. Per query:

    - ``Q = Sigma^-1 = diag(1 / variance)`` (6, 6) from the six GP variances, Eq. (9);
    - ``E = diag(xd_des^2) + lambda_E I`` and ``R = lambda_R E^-1`` (3, 3), Eq. (11);
    - ``K_P``, ``K_V`` from the infinite-horizon LQR of Eq. (4), in closed form since both
      penalties are diagonal.

    Far from the data the variance tends to ``signal_variance`` and ``xd_des`` to zero (with
    the default prior mean), so the gains tend to the far-field limit of
    :meth:`far_field_gains`.
    """

    def __init__(self, parameters: UncertaintyAwareParameters | None = None, **overrides) -> None:
        base = parameters or UncertaintyAwareParameters()
        self.parameters = UncertaintyAwareParameters(**{**base.__dict__, **overrides})
        self._gp: GaussianProcess | None = None
        self._one_shape: tuple[int, ...] | None = None  # a single query's, (D_in,)
        self.fit_result: GPFitResult | None = None

    def fit(
        self,
        inputs: ArrayLike,
        positions: ArrayLike,
        velocities: ArrayLike,
        *,
        optimize: bool = False,
    ) -> UncertaintyAwarePolicy:
        """Learn from demonstrations.

        Args:
            inputs: GP inputs, shape (T, D_in): the human hand position [m] in the paper.
            positions: demonstrated EE positions, shape (T, 3), [m].
            velocities: demonstrated EE velocities, shape (T, 3), [m/s].
            optimize: learn the GP hyperparameters by maximum marginal likelihood instead of
                using the given ones (see :meth:`GaussianProcess.fit`).

        Returns:
            ``self``; :attr:`fit_result` holds the GP's hyperparameters and likelihood.
        """
        inputs = finite_array(inputs, "inputs", ndim=2)
        positions = finite_array(positions, "positions", ndim=2)
        velocities = finite_array(velocities, "velocities", ndim=2)
        for array, name in ((positions, "positions"), (velocities, "velocities")):
            if array.shape[1] != 3:
                raise InputError(f"{name}: expected shape (T, 3), got {array.shape}")
            if array.shape[0] != inputs.shape[0]:
                raise InputError(
                    f"{name}: length {array.shape[0]} differs from inputs' {inputs.shape[0]}"
                )
        if inputs.shape[0] < 2:  # before the centroid, a mean of nothing
            raise InputError(f"inputs: need at least 2 samples, got {inputs.shape[0]}")
        p = self.parameters
        if p.mean == "centroid":
            mean: np.ndarray | Literal["zero", "constant"] = np.concatenate(
                [positions.mean(axis=0), np.zeros(3)]
            )
        else:
            mean = "zero" if p.mean == "zero" else "constant"
        gp = GaussianProcess(
            p.length_scale, p.signal_variance, p.noise_variance, mean=mean, method=p.gp_method
        )
        self.fit_result = gp.fit(inputs, np.hstack([positions, velocities]), optimize=optimize)
        self._gp, self._one_shape = gp, (inputs.shape[1],)
        return self

    @property
    def gp(self) -> GaussianProcess:
        """The fitted GP over ``[x_des, xd_des]``."""
        if self._gp is None:
            raise NotFittedError("UncertaintyAwarePolicy: call fit() before querying")
        return self._gp

    def __call__(self, query) -> ImpedanceCommand:
        """Impedance command for one input of shape (D_in,) or a batch of shape (M, D_in).

        A finite float64 array of shape (D_in,) (the 1 kHz loop's case) takes the per-tick
        path :meth:`command_one`, tested by one dot product; anything else (a batch, a list,
        a NaN) the checked one, which raises on a bad input.
        """
        gp = self._gp
        if (
            gp is not None
            and type(query) is np.ndarray
            and query.shape == self._one_shape
            and query.dtype == np.float64
            and math.isfinite(query.dot(query))
        ):
            return self.command_one(query)
        mean, variance = self.gp.predict(query)
        return reference_command(mean, variance, self.parameters.lambda_E, self.parameters.lambda_R)

    def command_one(self, query: np.ndarray) -> ImpedanceCommand:
        """The command of one query, unchecked: :meth:`__call__`'s numbers, bit for bit, with
        no validation and few NumPy calls (the 1 kHz loop's path).

        Args:
            query: a finite float64 array of shape (D_in,), the policy fitted; not checked.
        """
        mean, variance = self.gp.predict_one(query)  # variance: one float for all outputs
        return command_of_prediction(
            mean, variance, self.parameters.lambda_E, self.parameters.lambda_R
        )

    def penalties(self, query) -> tuple[np.ndarray, np.ndarray]:
        """The LQR penalties ``(Q, R)`` at a query: shapes (6, 6) and (3, 3) (batch: leading M)."""
        command = self(query)
        return _diag(1.0 / command.variance), _diag(self.parameters.lambda_R / command.energy)

    def far_field_gains(self) -> tuple[np.ndarray, np.ndarray]:
        """Diagonals ``(k_P, k_V)``, each (3,), that the gains tend to far from the data.

        There the variance tends to ``signal_variance`` (Sec. III-B), so ``Q -> I /
        signal_variance``, and ``xd_des`` to the prior mean's velocity ``m_v``, so
        ``R -> lambda_R / (m_v^2 + lambda_E)``.
        """
        p = self.parameters
        m_v = self.gp.prior_mean[3:]
        q = np.full(3, 1.0 / p.signal_variance)
        return lqr_gains_diagonal(q, q, p.lambda_R / (m_v**2 + p.lambda_E))


def _diag(diagonals: np.ndarray) -> np.ndarray:
    """Diagonal matrices from diagonals of shape (..., n): shape (..., n, n)."""
    return diagonals[..., :, None] * np.eye(diagonals.shape[-1])


def reference_command(
    mean: np.ndarray, variance: np.ndarray, lambda_E: float, lambda_R: float
) -> ImpedanceCommand:
    """The command of a GP prediction, Eq. (9)-(11), in NumPy: the readable reference of
    the compiled :func:`command_of_prediction`, and the checked path of
    :meth:`UncertaintyAwarePolicy.__call__`.

    Args:
        mean: the GP's ``[x_des, xd_des]``, shape (..., 6), [m, m/s].
        variance: their variances, shape (..., 6), > 0 (the GP floors them).
        lambda_E: energy regulariser of Eq. (11), [m^2/s^2], > 0.
        lambda_R: effort weight of Eq. (11), [s^2], > 0.
    """
    x_des, xd_des = mean[..., :3], mean[..., 3:]
    q = 1.0 / variance  # Q = Sigma^-1, diagonal                                      (Eq. 9)
    energy = xd_des**2 + lambda_E  # E = diag(xd_des^2) + lambda_E I                  (Eq. 11)
    r = lambda_R / energy  # R = lambda_R E^-1, diagonal                              (Eq. 11)
    # Both penalties are finite and > 0 by construction (the GP floors its variance above
    # zero, lambda_E > 0), so the closed-form LQR skips re-checking them on every query.
    k_P, k_V = lqr_gains_diagonal(q[..., :3], q[..., 3:], r, validate=False)
    return ImpedanceCommand(
        x_des=x_des,
        xd_des=xd_des,
        K_P=np.diag(k_P) if k_P.ndim == 1 else _diag(k_P),
        K_V=np.diag(k_V) if k_V.ndim == 1 else _diag(k_V),
        variance=variance,
        energy=energy,
    )


def command_of_prediction(
    mean: np.ndarray, variance: float, lambda_E: float, lambda_R: float
) -> ImpedanceCommand:
    """:func:`reference_command` of one prediction whose six outputs share one variance
    (the GP's), compiled: its numbers bit for bit, in one call to :func:`_command_gains`.

    Args:
        mean: ``[x_des, xd_des]``, a float64 array of shape (6,); not checked.
        variance: the outputs' shared variance, > 0; not checked.
        lambda_E, lambda_R: as for :func:`reference_command`.
    """
    gains = np.zeros((2, 3, 3))  # K_P, K_V: diagonal
    energy = np.empty(3)
    _command_gains(mean, variance, lambda_E, lambda_R, gains, energy)
    return ImpedanceCommand(
        x_des=mean[:3],
        xd_des=mean[3:],
        K_P=gains[0],
        K_V=gains[1],
        variance=np.full(6, variance),
        energy=energy,
    )


@kernel(NONE(IN_1D, FLOAT, FLOAT, FLOAT, OUT_3D, OUT_1D))
def _command_gains(mean, variance, lambda_E, lambda_R, gains, energy):
    """The optimisation of :func:`reference_command` for one query: the diagonals of
    ``K_P = gains[0]`` and ``K_V = gains[1]`` (each (3, 3), zero off the diagonal, as the
    caller allocates them) and ``energy`` (3,).

    ``mean`` (6,) is the GP's ``[x_des, xd_des]``, ``variance`` their shared variance, so
    ``q_pos = q_vel = 1 / variance`` and ``r = lambda_R / energy`` per axis. The same IEEE
    operations in the same order as the reference, no reassociation, and correctly rounded
    square roots, as NumPy's: its numbers bit for bit, on any CPU.
    """
    q = 1.0 / variance
    for i in range(3):
        v = mean[3 + i]
        e = v * v + lambda_E
        energy[i] = e
        q_over_r = q / (lambda_R / e)
        k_P = math.sqrt(q_over_r)
        gains[0, i, i] = k_P
        gains[1, i, i] = math.sqrt(q_over_r + 2.0 * k_P)
