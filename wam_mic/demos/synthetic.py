"""A seeded synthetic demonstration of the collaborative bag-carrying task (Sec. IV-A).

A stand-in for a recorded demonstration: the human hand lifts the bag along ``x3``, pauses,
then carries it along ``x2`` towards the table, and the robot's EE, holding the bag's other
handle, follows with a short lag. Positions are in the task frame (the robot's frame 0, at the
shoulder), as the paper gives its hand positions. The nominal timing puts the lift's peak speed
at ~1.5 s and the carry's at ~5.5 s, where the paper's Fig. 4 has its stiffness peaks.

Human-like variability comes from a seeded generator: segment timing and amplitude, a slow
sideways sway, and a small physiological tremor (8-12 Hz) on the hand that the bag filters out
before it reaches the EE. The whole demonstration is finally translated so that one hand sample
lies exactly on :data:`DEMONSTRATED_POINT`, from which the paper's p1, p2, p3 are measured.

``wam-mic demos synthetic OUT.npz`` (or ``OUT.csv``) writes one.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from wam_mic._validate import finite_scalar
from wam_mic.demos.format import MAX_SAMPLES, Demonstration
from wam_mic.errors import InputError

DEMONSTRATED_POINT = np.array([0.9162, 0.1053, -0.1760])
"""The demonstrated hand position [m] from which p1, p2, p3 lie 0.1, 0.2, 0.5 m along -x1."""

HANDLE_SPAN = 0.37
"""Distance [m] between the bag's two grip points, the robot's and the human's: the
demonstrations' hand-to-EE offset along x1, and the simulated bag's
(:attr:`wam_mic.sim.scene.SceneConfig.handle_span`)."""


@dataclass(frozen=True)
class BagCarryingScript:
    """Nominal hand motion of the bag-carrying task; lengths [m], times [s]."""

    start: tuple[float, float, float] = (0.92, -0.20, -0.45)
    """Hand position at rest before the lift."""
    lift_height: float = 0.274
    """Rise of the hand along +x3."""
    carry_distance: float = 0.62
    """Travel of the hand along +x2 towards the table."""
    lift_window: tuple[float, float] = (0.5, 2.5)
    """Start and end of the lift (minimum-jerk)."""
    carry_window: tuple[float, float] = (3.5, 7.5)
    """Start and end of the carry (minimum-jerk)."""
    duration: float = 8.0
    """Length of the demonstration."""
    ee_offset: tuple[float, float, float] = (-HANDLE_SPAN, 0.0, 0.0)
    """EE position minus hand position: the span of the bag between its handles."""
    ee_lag: float = 0.04
    """Delay with which the EE, pulled through the bag, follows the hand."""
    sway: float = 0.012
    """Amplitude of the hand's slow sideways (x1) sway during the carry."""
    tremor: float = 3e-4
    """Amplitude of the hand's physiological tremor."""
    timing_jitter: float = 0.08
    """Standard deviation of each segment boundary's timing."""
    amplitude_jitter: float = 0.03
    """Relative standard deviation of the lift height and carry distance."""


def _min_jerk(t: np.ndarray, start: float, end: float) -> np.ndarray:
    """Minimum-jerk profile from 0 to 1 over [start, end], constant outside: shape of ``t``."""
    s = np.clip((t - start) / (end - start), 0.0, 1.0)
    return s**3 * (10.0 - 15.0 * s + 6.0 * s**2)


@dataclass(frozen=True)
class ScriptedMotion:
    """One seeded draw of the task's motion, in continuous time (task frame, [m], [s])."""

    script: BagCarryingScript
    lift: tuple[float, float]
    """Start and end of this draw's lift [s]."""
    carry: tuple[float, float]
    """Start and end of this draw's carry [s]."""
    height: float
    distance: float
    sway_phase: float
    lean: float
    drop: float
    tremor_freq: np.ndarray
    tremor_phase: np.ndarray
    shift: np.ndarray
    """Translation that puts the hand on :data:`DEMONSTRATED_POINT` at :attr:`t_pass`."""
    t_pass: float
    """When the hand passes through :data:`DEMONSTRATED_POINT` [s]: mid-carry, on a 10 ms
    grid so that every sample rate of 100 Hz or a multiple of it has a sample there."""

    def _path(self, t: np.ndarray) -> np.ndarray:
        s_lift, s_carry = _min_jerk(t, *self.lift), _min_jerk(t, *self.carry)
        sway = (
            self.script.sway * np.sin(np.pi * s_carry + self.sway_phase) * np.sin(np.pi * s_carry)
        )
        rise = self.height * s_lift + self.drop * s_carry
        return np.asarray(self.script.start) + np.stack(
            [self.lean * s_lift + sway, self.distance * s_carry, rise], axis=-1
        )

    def _tremor(self, t: np.ndarray) -> np.ndarray:
        phase = 2.0 * np.pi * self.tremor_freq * t[..., None] + self.tremor_phase
        return self.script.tremor * np.sin(phase)

    def hand(self, t) -> np.ndarray:
        """Hand position(s) at time(s) ``t`` [s]: shape ``t.shape + (3,)``, [m]."""
        t = np.asarray(t, dtype=float)
        return self._path(t) + self._tremor(t) + self.shift

    def ee(self, t) -> np.ndarray:
        """EE position(s) at ``t``: the tremor-free hand path, lagged and offset by the bag."""
        t = np.asarray(t, dtype=float)
        return self._path(t - self.script.ee_lag) + np.asarray(self.script.ee_offset) + self.shift


def scripted_motion(seed: int = 0, script: BagCarryingScript | None = None) -> ScriptedMotion:
    """Draw the task's motion with the variability of ``seed`` (``numpy.random.default_rng``)."""
    script = script or BagCarryingScript()
    rng = np.random.default_rng(seed)
    lift = tuple(np.add(script.lift_window, rng.normal(0.0, script.timing_jitter, 2)))
    carry = tuple(np.add(script.carry_window, rng.normal(0.0, script.timing_jitter, 2)))
    height = script.lift_height * (1.0 + rng.normal(0.0, script.amplitude_jitter))
    distance = script.carry_distance * (1.0 + rng.normal(0.0, script.amplitude_jitter))
    sway_phase = rng.uniform(0.0, 2.0 * np.pi)
    # Humans do not move along one axis only: some forward lean during the lift and some
    # drop of the hand as the arm extends during the carry.
    lean, drop = rng.normal(0.0, 0.01), rng.normal(0.0, 0.01)
    tremor_freq = rng.uniform(8.0, 12.0, 3)
    tremor_phase = rng.uniform(0.0, 2.0 * np.pi, 3)
    motion = ScriptedMotion(
        script,
        lift,
        carry,
        height,
        distance,
        sway_phase,
        lean,
        drop,
        tremor_freq,
        tremor_phase,
        shift=np.zeros(3),
        t_pass=round(50.0 * (carry[0] + carry[1])) / 100.0,
    )
    shift = DEMONSTRATED_POINT - motion.hand(motion.t_pass)
    return dataclasses.replace(motion, shift=shift)


def rate_bounds(script: BagCarryingScript | None = None) -> tuple[float, float]:
    """The lowest and highest sample rate [Hz] of a demonstration of ``script``: its
    ``round(duration * rate) + 1`` samples are at least 2 (a start and an end, what a
    demonstration needs) and at most :data:`~wam_mic.demos.format.MAX_SAMPLES` (what a
    demonstration file may hold): ``1 / duration`` and ``(MAX_SAMPLES - 1) / duration``,
    0.125 Hz and 249,999.875 Hz for the default 8 s."""
    duration = (script or BagCarryingScript()).duration
    return 1.0 / duration, (MAX_SAMPLES - 1) / duration


def check_rate(rate, field: str, script: BagCarryingScript | None = None) -> float:
    """Return ``rate`` [Hz] as a float, or raise :class:`InputError` naming ``field`` and
    the admissible range unless it is within :func:`rate_bounds` of ``script``."""
    value = finite_scalar(rate, field)
    low, high = rate_bounds(script)
    if not low <= value <= high:
        duration = (script or BagCarryingScript()).duration
        raise InputError(
            f"{field}: must be from {low:.10g} to {high:.10g} Hz (at least 2 and at most "
            f"MAX_SAMPLES = {MAX_SAMPLES:,} samples over the demonstration's {duration:g} s), "
            f"got {rate!r}"
        )
    return value


def bag_carrying_demonstration(
    seed: int = 0, rate: float = 100.0, script: BagCarryingScript | None = None
) -> Demonstration:
    """Generate one demonstration of the bag-carrying task, without physics.

    Args:
        seed: seed of the variability (``numpy.random.default_rng``).
        rate: sample rate [Hz], within :func:`rate_bounds` (at least 2 samples, at most
            :data:`~wam_mic.demos.format.MAX_SAMPLES`).
        script: the nominal motion; the defaults give ~8 s from below the table to its side.

    Returns:
        The demonstration, hand and EE in the task frame; EE velocities are central finite
        differences of the sampled EE positions, as a recording would give them.

    Raises:
        InputError: ``rate`` is outside :func:`rate_bounds`, before anything is computed.
    """
    rate = check_rate(rate, "rate", script)
    motion = scripted_motion(seed, script)
    time = np.arange(round(motion.script.duration * rate) + 1) / rate
    x = motion.ee(time)
    xd = np.gradient(x, time, axis=0)
    meta = f"wam_mic.demos.synthetic.bag_carrying_demonstration(seed={seed}, rate={rate})"
    return Demonstration(time=time, hand=motion.hand(time), x=x, xd=xd, meta=meta)
