"""The GMM/GMR minimal intervention baseline of Calinon et al. (2014), as compared in Sec. IV-D."""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike
from scipy.linalg import lapack

from wam_mic._validate import finite_array, spd_matrix
from wam_mic.errors import InputError, NotFittedError
from wam_mic.gains.lqr import N_DOF, LQRSolver, lqr_gains
from wam_mic.learning.gmm import Conditioner, GaussianMixture
from wam_mic.policy.command import ImpedanceCommand
from wam_mic.policy.parameters import N_COMPONENTS, GMRParameters


class _PerTick(NamedTuple):
    """What the per-tick path of :class:`GMRPolicy` needs, prepared by its ``fit``."""

    conditioner: Conditioner
    """GMR on the input dimensions."""
    lqr: LQRSolver
    """The Riccati solver for the fitted ``R``."""
    energy: np.ndarray
    """``diag(lambda_R R^-1)``, shape (3,), [m^2/s^2]."""


class GMRPolicy:
    """Minimal intervention control from a GMM of the demonstrations (Calinon et al., 2014).

    A GMM of ``n_components`` full-covariance Gaussians models the joint density of
    ``[input, x, xd]`` (the input is the human hand position in the paper, shape (D_in,); ``x``
    and ``xd`` the EE position [m] and velocity [m/s]). Per query, GMR gives the conditional
    mean ``[x_des, xd_des]`` and full covariance ``Sigma`` (6, 6) of ``[x, xd]``, and

    - ``Q = Sigma^-1`` (6, 6): full, so the gains couple the axes as the data correlate them;
    - ``R`` (3, 3): constant, symmetric positive definite;
    - ``K_P``, ``K_V`` (3, 3) from the general infinite-horizon Riccati solution of Eq. (4),
      :func:`wam_mic.gains.lqr_gains`.

    One query of shape (D_in,) (the 1 kHz loop's case) takes a per-tick path that checks only
    its shape: GMR by :meth:`Conditioner.one <wam_mic.learning.Conditioner.one>`, the
    Riccati solution by an :class:`~wam_mic.gains.lqr.LQRSolver` prepared for ``R`` at
    :meth:`fit`, and nothing validated that is valid by construction. A batch takes the
    checked general path (:meth:`GaussianMixture.condition`, :func:`lqr_gains`); the two
    agree to round-off (tests/test_gmm.py).

    ``Sigma`` models the variability of the demonstrations, not the uncertainty of the
    prediction: far from the data it tends to the conditional covariance of one component
    (the one of largest log density), so the gains stay as high as near the data (Fig. 7).

    **R.** Given to the constructor or to :meth:`fit` (the latter wins). For a like-for-like
    comparison, pass the mean of the proposed policy's ``R_t`` over the demonstration. Without
    one, ``fit`` uses the mean-effort rule: Eq. (11) applied to the mean demonstrated energy,

        R = lambda_R (mean_t E_t)^-1,   E_t = diag(xd_t^2) + lambda_E I,

    from the training velocities, i.e. ``R = diag(lambda_R / (mean_t xd_t^2 + lambda_E))``.
    (This is the ``R`` of the mean energy, not the mean of ``R_t``, which the slowest samples
    would dominate.)
    """

    def __init__(self, parameters: GMRParameters | None = None, *, R=None, **overrides) -> None:
        base = parameters or GMRParameters()
        self.parameters = GMRParameters(**{**base.__dict__, **overrides})
        self._R_given = None if R is None else _check_R(R)
        self._R: np.ndarray | None = None
        self._gmm: GaussianMixture | None = None
        self._n_inputs = 0
        self._per_tick: _PerTick | None = None

    def fit(
        self,
        inputs: ArrayLike | Sequence[ArrayLike],
        positions: ArrayLike | Sequence[ArrayLike],
        velocities: ArrayLike | Sequence[ArrayLike],
        *,
        n_components: int = N_COMPONENTS,
        seed: int | np.random.Generator | None = 0,
        R: ArrayLike | None = None,
    ) -> GMRPolicy:
        """Fit the GMM in the joint space ``[input, x, xd]`` and fix ``R``.

        Args:
            inputs: one demonstration, shape (T, D_in), or a list of them, shapes (T_n, D_in):
                the human hand position [m] in the paper. A list keeps the demonstration
                boundaries that the time-based seeding needs; a single array is one sequence.
            positions: EE positions [m], shape (T, 3), or a list like ``inputs``.
            velocities: EE velocities [m/s], shape (T, 3), or a list like ``inputs``.
            n_components: number of Gaussians (the paper: 4 for 5 demonstrations).
            seed: seed or generator of the k-means start (``init=GMMInit.KMEANS_PLUSPLUS``);
                the default time-based start is deterministic and ignores it.
            R: constant effort penalty, shape (3, 3), SPD, [s^4/m^2]; overrides the
                constructor's. Without either, the mean-effort rule of the class docstring.

        Returns:
            ``self``.

        Raises:
            InputError: bad data (the message names ``inputs``, ``positions``,
                ``velocities`` or ``R``).
        """
        inputs_list, positions_list, velocities_list = _as_demos(inputs, positions, velocities)
        lengths = [len(a) for a in inputs_list]
        n_samples = sum(lengths)
        if isinstance(n_components, bool) or not isinstance(n_components, int | np.integer):
            raise InputError(f"n_components: expected an integer, got {n_components!r}")
        if n_samples < n_components:
            raise InputError(
                f"inputs: {n_samples} samples in total, fewer than n_components = {n_components}"
            )
        R_fit = _check_R(R) if R is not None else self._R_given
        xd = np.concatenate(velocities_list)
        if R_fit is None:
            mean_energy = np.mean(xd**2, axis=0) + self.parameters.lambda_E
            R_fit = np.diag(self.parameters.lambda_R / mean_energy)
            R_fit.setflags(write=False)
        data = np.hstack([np.concatenate(inputs_list), np.concatenate(positions_list), xd])
        p = self.parameters
        self._gmm = GaussianMixture.fit(
            data,
            n_components,
            init=p.init,
            lengths=lengths,
            reg_covar=p.reg_covar,
            tol=p.tol,
            max_iter=p.max_iter,
            seed=seed,
        )
        self._R = R_fit
        self._n_inputs = inputs_list[0].shape[1]
        energy = p.lambda_R * np.diag(np.linalg.inv(R_fit))
        energy.setflags(write=False)
        self._per_tick = _PerTick(
            self._gmm.conditioner(self.input_indices), LQRSolver(R_fit), energy
        )
        return self

    @property
    def gmm(self) -> GaussianMixture:
        """The fitted joint GMM over ``[input, x, xd]``, dimension D_in + 6."""
        if self._gmm is None:
            raise NotFittedError("GMRPolicy: call fit() before querying")
        return self._gmm

    @property
    def R(self) -> np.ndarray:
        """The constant effort penalty, shape (3, 3), [s^4/m^2]."""
        if self._R is None:
            raise NotFittedError("GMRPolicy: call fit() before querying")
        return self._R

    @property
    def input_indices(self) -> np.ndarray:
        """Indices of the input dimensions in the joint GMM, shape (D_in,)."""
        return np.arange(self._n_inputs)

    def predict(self, query) -> tuple[np.ndarray, np.ndarray]:
        """GMR mean ``[x_des, xd_des]`` (6,) and full covariance ``Sigma`` (6, 6) of the EE
        state at a query (D_in,); a batch (M, D_in) gives (M, 6) and (M, 6, 6)."""
        gmm = self.gmm
        query = finite_array(query, "query", ndim=(1, 2))
        if query.shape[-1] != self._n_inputs:
            raise InputError(
                f"query: expected {self._n_inputs} input values per query, got {query.shape[-1]}"
            )
        try:
            return gmm.condition(self.input_indices, query)
        except InputError as exc:  # an empty batch or the far-query overflow: name our field
            raise InputError(f"query: {str(exc).removeprefix('x_in: ')}") from None

    def penalties(self, query) -> tuple[np.ndarray, np.ndarray]:
        """The LQR penalties ``(Q, R)`` at a query: shapes (6, 6) and (3, 3) (batch: leading M).

        ``Q = Sigma^-1`` via the eigendecomposition of ``Sigma`` (symmetrised), with the
        eigenvalues of ``Sigma`` floored at ``reg_covar``. For a fitted GMM ``Sigma >=
        reg_covar I`` holds exactly, so the floor only removes round-off below that bound and
        ``Q`` is symmetric positive definite with ``||Q|| <= 1 / reg_covar``.
        """
        _, covariance = self.predict(query)
        Q = _inverse_spd(covariance, self.parameters.reg_covar)
        R = np.broadcast_to(self.R, (*covariance.shape[:-2], N_DOF, N_DOF)).copy()
        return Q, R

    def __call__(self, query) -> ImpedanceCommand:
        """Impedance command for one input of shape (D_in,) or a batch of shape (M, D_in).

        ``x_des``, ``xd_des``: the GMR mean; ``K_P``, ``K_V``: the Riccati gains for
        ``Q = Sigma^-1`` and the constant ``R``; ``variance``: the diagonal of ``Sigma``
        (6,), [m^2, m^2/s^2]; ``energy``: ``diag(lambda_R R^-1)`` (3,), [m^2/s^2], the energy
        for which Eq. (11) would give this ``R`` (constant over queries).

        A float64 array of shape (D_in,) takes the per-tick path of the class docstring;
        anything else (a batch, a list) the checked one.
        """
        per_tick = self._per_tick
        if (
            per_tick is not None
            and type(query) is np.ndarray
            and query.shape == (self._n_inputs,)
            and query.dtype == np.float64
        ):
            return self._command(per_tick, query)
        mean, covariance = self.predict(query)
        Q = _inverse_spd(covariance, self.parameters.reg_covar)
        if Q.ndim == 2:
            K_P, K_V = lqr_gains(Q, self.R)
        else:
            gains = [lqr_gains(Q_m, self.R) for Q_m in Q]
            K_P = np.stack([g[0] for g in gains])
            K_V = np.stack([g[1] for g in gains])
        return ImpedanceCommand(
            x_des=mean[..., :N_DOF],
            xd_des=mean[..., N_DOF:],
            K_P=K_P,
            K_V=K_V,
            variance=np.diagonal(covariance, axis1=-2, axis2=-1).copy(),
            energy=np.broadcast_to(
                self.parameters.lambda_R * np.diag(np.linalg.inv(self.R)), mean[..., :N_DOF].shape
            ).copy(),
        )

    def _command(self, per_tick: _PerTick, query: np.ndarray) -> ImpedanceCommand:
        """The per-tick path: one query (D_in,), float64, of the right length."""
        try:
            mean, covariance = per_tick.conditioner.one(query)
        except InputError as exc:  # a NaN, or the far-query overflow: name our field
            raise InputError(f"query: {str(exc).removeprefix('x_in: ')}") from None
        # Q = Sigma^-1 with the eigenvalue floor of _inverse_spd; LAPACK's symmetric solver
        # directly, as numpy.linalg.eigh costs twice as much on a 6x6 matrix.
        eigenvalues, vectors, info = lapack.dsyevd(covariance)
        if info != 0:
            Q = _inverse_spd(covariance, self.parameters.reg_covar)
        else:
            Q = (vectors / np.maximum(eigenvalues, self.parameters.reg_covar)) @ vectors.T
        K_P, K_V = per_tick.lqr.gains(Q)
        return ImpedanceCommand(
            x_des=mean[:N_DOF],
            xd_des=mean[N_DOF:],
            K_P=K_P,
            K_V=K_V,
            variance=covariance.diagonal().copy(),
            energy=per_tick.energy.copy(),
        )


def _inverse_spd(covariance: np.ndarray, floor: float) -> np.ndarray:
    """``Sigma^-1`` of (..., n, n) covariances, eigenvalues of ``Sigma`` floored at ``floor``."""
    sym = 0.5 * (covariance + np.swapaxes(covariance, -1, -2))
    eigenvalues, vectors = np.linalg.eigh(sym)
    inverse = (vectors / np.maximum(eigenvalues, floor)[..., None, :]) @ np.swapaxes(
        vectors, -1, -2
    )
    return 0.5 * (inverse + np.swapaxes(inverse, -1, -2))


def _check_R(R) -> np.ndarray:
    """``R`` as a read-only, exactly symmetric (3, 3) array, or :class:`NotSPDError` unless
    symmetric positive definite."""
    R = spd_matrix(R, "R", N_DOF)
    R = 0.5 * (R + R.T)
    R.setflags(write=False)
    return R


def _as_demos(inputs, positions, velocities):
    """Lists of per-demonstration arrays (T_n, D_in), (T_n, 3), (T_n, 3), validated."""
    if isinstance(inputs, list | tuple):
        n_demos = len(inputs)
        if n_demos == 0:
            raise InputError("inputs: the list of demonstrations is empty")
        for value, name in ((positions, "positions"), (velocities, "velocities")):
            if not isinstance(value, list | tuple) or len(value) != n_demos:
                raise InputError(
                    f"{name}: expected a list of {n_demos} demonstrations, like inputs"
                )
        names = [f"[{n}]" for n in range(n_demos)]
    else:
        inputs, positions, velocities = [inputs], [positions], [velocities]
        names = [""]
    out_in, out_x, out_xd = [], [], []
    n_inputs = None
    for tag, u, x, xd in zip(names, inputs, positions, velocities, strict=True):
        u = finite_array(u, f"inputs{tag}", ndim=2)
        x = finite_array(x, f"positions{tag}", ndim=2)
        xd = finite_array(xd, f"velocities{tag}", ndim=2)
        if u.shape[0] < 1 or u.shape[1] < 1:
            raise InputError(f"inputs{tag}: expected shape (T, D_in) with T, D_in >= 1")
        if n_inputs is None:
            n_inputs = u.shape[1]
        elif u.shape[1] != n_inputs:
            raise InputError(f"inputs{tag}: {u.shape[1]} columns, but inputs[0] has {n_inputs}")
        for array, name in ((x, "positions"), (xd, "velocities")):
            if array.shape[1] != N_DOF:
                raise InputError(f"{name}{tag}: expected shape (T, 3), got {array.shape}")
            if array.shape[0] != u.shape[0]:
                raise InputError(
                    f"{name}{tag}: length {array.shape[0]} differs from inputs{tag}' {u.shape[0]}"
                )
        out_in.append(u)
        out_x.append(x)
        out_xd.append(xd)
    return out_in, out_x, out_xd
