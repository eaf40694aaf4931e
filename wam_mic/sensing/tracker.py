"""The hand tracker: what the policy sees of the human's hand (noise, latency and faults)."""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from wam_mic.errors import InputError


@dataclass(frozen=True)
class Window:
    """A time window ``[start, start + duration)``, [s]."""

    start: float
    duration: float

    def __post_init__(self) -> None:
        if not self.start >= 0:
            raise InputError(f"start: must be >= 0 s, got {self.start}")
        if not self.duration > 0:
            raise InputError(f"duration: must be > 0 s, got {self.duration}")

    def covers(self, t: np.ndarray) -> np.ndarray:
        """Whether each time of ``t`` (N,) [s] lies in the window: shape (N,), bool."""
        return (t >= self.start) & (t < self.start + self.duration)


@dataclass(frozen=True)
class Outlier:
    """A one-sample jump: ``offset`` (3,) [m] added at the tick nearest ``time`` [s]."""

    time: float
    offset: tuple[float, float, float]

    def __post_init__(self) -> None:
        if not self.time >= 0:
            raise InputError(f"time: must be >= 0 s, got {self.time}")


@dataclass(frozen=True)
class Tracker:
    """A motion tracker's model, applied to the true hand path on the control ticks.

    In order: the tracked hand lags the true one by ``latency``; Gaussian noise of
    ``noise_std`` is added to every sample and axis; each outlier adds its offset to one
    sample; in a freeze the last sample before it repeats; in a dropout the samples are NaN
    (no measurement). A tracker with all defaults is perfect: the tracked hand is the true
    one, bit for bit.
    """

    noise_std: float = 0.0
    """Standard deviation of Gaussian noise on every sample and axis, [m]."""
    latency: float = 0.0
    """Delay of the tracked hand behind the true one, [s]."""
    dropouts: tuple[Window, ...] = ()
    """Windows in which the tracker gives no sample (NaN)."""
    freezes: tuple[Window, ...] = ()
    """Windows in which the tracker repeats its last sample."""
    outliers: tuple[Outlier, ...] = ()
    """One-sample jumps."""

    def __post_init__(self) -> None:
        if not self.noise_std >= 0:
            raise InputError(f"noise_std: must be >= 0 m, got {self.noise_std}")
        if not self.latency >= 0:
            raise InputError(f"latency: must be >= 0 s, got {self.latency}")
        # One fault at a time: each window's own account (its lost ticks, its hold, its
        # compliant time) is then that of the ticks it alone covers.
        faults = sorted(
            [(w.start, w.start + w.duration, f"dropouts[{i}]") for i, w in enumerate(self.dropouts)]
            + [(w.start, w.start + w.duration, f"freezes[{i}]") for i, w in enumerate(self.freezes)]
        )
        for (start, end, name), (later, _, other) in itertools.pairwise(faults):
            if later < end:
                raise InputError(
                    f"{other}: starts at {later:g} s, inside {name} [{start:g}, {end:g}) s; "
                    "faults may not overlap (make them one window, or one after the other)"
                )

    @property
    def stochastic(self) -> bool:
        """Whether the tracked hand depends on the random generator."""
        return self.noise_std > 0.0

    def track(
        self,
        time: np.ndarray,
        hand: Callable[[np.ndarray], np.ndarray],
        rng: np.random.Generator | None = None,
    ) -> np.ndarray:
        """The tracked hand at the ticks ``time`` (N,) [s].

        Args:
            time: tick times, shape (N,), [s], increasing.
            hand: the true hand path, times (N,) -> positions (N, 3) [m].
            rng: the generator of the noise (needed when ``noise_std > 0``).

        Returns:
            Shape (N, 3), [m]; NaN rows where the tracker drops out.
        """
        time = np.asarray(time, dtype=float)
        tracked = np.array(hand(time - self.latency if self.latency else time), dtype=float)
        if self.noise_std > 0.0:
            if rng is None:
                raise ValueError("a noisy tracker needs a random generator")
            tracked += rng.normal(0.0, self.noise_std, tracked.shape)
        for outlier in self.outliers:
            if time[0] <= outlier.time <= time[-1]:
                tracked[np.argmin(np.abs(time - outlier.time))] += outlier.offset
        for freeze in self.freezes:
            inside = np.flatnonzero(freeze.covers(time))
            if len(inside):
                tracked[inside] = tracked[max(inside[0] - 1, 0)]
        for dropout in self.dropouts:
            tracked[dropout.covers(time)] = np.nan
        return tracked
