"""Input checks shared by the maths modules: finite arrays of the right shape, positive scalars."""

from __future__ import annotations

import numpy as np

from wam_mic.errors import InputError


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
