"""Input checks shared by the maths modules: finite arrays, positive scalars, SPD matrices."""

from __future__ import annotations

import numpy as np

from wam_mic.errors import InputError, NotSPDError


def finite_array(value, field: str, *, ndim: int | tuple[int, ...] | None = None) -> np.ndarray:
    """Return ``value`` as a float64 array, or raise :class:`InputError` naming ``field``.

    Rejects NaN and inf, and (when ``ndim`` is given) any other number of dimensions.
    """
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{field}: not a numeric array ({exc})") from None
    allowed = (ndim,) if isinstance(ndim, int) else ndim
    if allowed is not None and array.ndim not in allowed:
        raise InputError(
            f"{field}: expected {' or '.join(f'{n}-D' for n in allowed)} array, "
            f"got shape {array.shape}"
        )
    if not np.all(np.isfinite(array)):
        bad = int(np.size(array) - np.count_nonzero(np.isfinite(array)))
        raise InputError(f"{field}: contains {bad} NaN or inf value(s)")
    return array


def positive_scalar(value, field: str) -> float:
    """Return ``value`` as a float, or raise :class:`InputError` unless it is finite and > 0."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{field}: expected a positive number, got {value!r}") from None
    if not np.isfinite(number) or number <= 0.0:
        raise InputError(f"{field}: must be a finite number > 0, got {value!r}")
    return number


def spd_matrix(matrix, field: str, size: int) -> np.ndarray:
    """Return ``matrix`` as a float array after checking it is a symmetric positive-definite
    ``(size, size)`` matrix; raise :class:`NotSPDError` naming ``field`` otherwise."""
    matrix = finite_array(matrix, field, ndim=2)
    if matrix.shape != (size, size):
        raise InputError(f"{field}: expected shape ({size}, {size}), got {matrix.shape}")
    scale = max(float(np.max(np.abs(matrix))), np.finfo(float).tiny)
    if np.max(np.abs(matrix - matrix.T)) > 1e-10 * scale:
        raise NotSPDError(f"{field}: not symmetric")
    try:
        np.linalg.cholesky(matrix)
    except np.linalg.LinAlgError:
        eig_min = float(np.min(np.linalg.eigvalsh(0.5 * (matrix + matrix.T))))
        raise NotSPDError(
            f"{field}: not positive definite (smallest eigenvalue {eig_min:.3g})"
        ) from None
    return matrix
