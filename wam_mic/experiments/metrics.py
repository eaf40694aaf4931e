"""Numbers that summarise a run: tracking, gain peaks, perturbation responses, probe gains,
the human's effort, the tracker's faults and the run's status."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from wam_mic.demos.format import Demonstration
from wam_mic.sim.log import TickLog
from wam_mic.sim.playback import ForcePulse, pulse_windows

AXES = ("x1", "x2", "x3")


def _per_axis(values) -> dict[str, float]:
    return {axis: float(v) for axis, v in zip(AXES, values, strict=True)}


def tracking(log: TickLog, reference: Demonstration) -> dict:
    """RMS errors of the EE against the demonstrated EE path, per axis.

    The reference is interpolated at the tick times within the demonstration's time span.

    Returns:
        ``{"rms_position_m": {x1, x2, x3, norm}, "rms_velocity_mps": {...}}``.
    """
    inside = (log.time >= reference.time[0]) & (log.time <= reference.time[-1])
    t = log.time[inside]
    out = {}
    for key, actual, demo in (
        ("rms_position_m", log.x[inside], reference.x),
        ("rms_velocity_mps", log.xd[inside], reference.xd),
    ):
        ref = np.stack([np.interp(t, reference.time, demo[:, i]) for i in range(3)], axis=1)
        error = actual - ref
        out[key] = {
            **_per_axis(np.sqrt(np.mean(error**2, axis=0))),
            "norm": float(np.sqrt(np.mean(np.sum(error**2, axis=1)))),
        }
    return out


PEAK_RTOL = 1e-9
"""Relative tolerance within which a stiffness counts as its peak (for the peak's time)."""


def gain_peaks(log: TickLog) -> dict:
    """Largest stiffness and damping per axis (the diagonals of K_P, K_V) and when they occur."""
    k_P = np.diagonal(log.command.K_P, axis1=1, axis2=2)
    k_V = np.diagonal(log.command.K_V, axis1=1, axis2=2)
    peak = k_P.max(axis=0)
    # The first tick within PEAK_RTOL of the peak: where the stiffness plateaus (the GMM's
    # carry holds its maximum to 1e-11 over 1.7 s) an argmax would pick a tick by rounding.
    at_peak = k_P >= peak * (1.0 - PEAK_RTOL)
    return {
        "max_stiffness": _per_axis(peak),
        "peak_time_s": _per_axis(log.time[np.argmax(at_peak, axis=0)]),
        "max_damping": _per_axis(k_V.max(axis=0)),
    }


RECOVERY_RADIUS = 0.01
"""[m]: a perturbed EE has recovered once back within this distance of its reference."""
RECOVERY_HOLD = 0.5
"""[s]: ... and stays there this long."""
RESPONSE_TIME = 1.0
"""[s] after a pulse's end that its ``response_deviation_m`` covers: its direct response,
the paper's Fig. 5. The stiff directions (~120 N/m per unit mass, critically damped by the
LQR, ~11 rad/s) settle in a few tenths of a second; a soft direction, displaced, stays so
for the rest of the run, and what follows from that displacement (another configuration of
the arm, another lag at the carry's end) shows in ``max_deviation_m`` later in the window."""


def perturbation_responses(
    log: TickLog,
    pulses: Sequence[ForcePulse],
    reference: TickLog | Sequence[TickLog] | None = None,
    settle: float = 0.5,
) -> list[dict]:
    """For each pulse, how far it pushed the EE, per axis, [m], and how long it took back.

    Each pulse is read over its window: from its onset until the next pulse starts or the run
    ends (:func:`~wam_mic.sim.playback.pulse_windows`). ``reference`` is what the perturbed EE
    is compared with there:

    - a sequence, one log per pulse: pulse k's counterfactual (``log.counterfactuals``: the
      run from pulse k's onset with pulse k removed, over the ticks of its window), so each
      number is pulse k's own effect, whatever the pulses before it left behind;
    - one log of the run's ticks (the same run without any pulse), for every pulse.

    Against it: ``max_deviation_m``, the largest ``|x - x_ref|`` per axis over the window;
    ``response_deviation_m``, the same over the pulse and the :data:`RESPONSE_TIME` after it
    (within the window);
    ``recovery_s``, the time from the pulse's end until the EE is back within
    :data:`RECOVERY_RADIUS` of the reference and stays there :data:`RECOVERY_HOLD` within the
    window (``None`` if it never is: the window ends first; 0 for a pulse that moved nothing);
    ``saturated_fraction``, the share of the pulse's ticks whose torque demand was clipped
    (WAM runs; ``None`` otherwise), and ``reference_saturated_fraction``, the same share in
    the reference, on the same ticks.

    Without ``reference``, the deviation is the change of the tracking error ``x - x_des``
    from its value at the onset, while the pulse acts and ``settle`` s after, and there is no
    ``recovery_s``.
    """
    out = []
    windows = pulse_windows(pulses, log.time)
    shared: TickLog | None = None
    per_pulse: list[TickLog] | None = None
    if isinstance(reference, TickLog):
        shared = reference
    elif reference is not None:
        per_pulse = list(reference)
    for k, (pulse, (first, stop)) in enumerate(zip(pulses, windows, strict=True)):
        entry = {
            "start_s": float(pulse.start),
            "duration_s": float(pulse.duration),
            "force_N": [float(f) for f in pulse.force],
        }
        acting = pulse.active(log.time)
        ref = shared if per_pulse is None else per_pulse[k]
        if ref is not None:
            # The reference's ticks within the run's: a counterfactual starts at the onset.
            offset = int(np.searchsorted(log.time, ref.time[0])) if len(ref) else first
            span = slice(first - offset, stop - offset)
            x_ref, time = ref.x[span], log.time[first:stop]
            if len(x_ref) != stop - first:
                raise ValueError(f"reference of pulse {k}: does not cover its window")
            distance = log.x[first:stop] - x_ref
            deviation = np.abs(distance).max(axis=0) if len(distance) else np.zeros(3)
            entry["max_deviation_m"] = _per_axis(deviation)
            early = time <= pulse.start + pulse.duration + RESPONSE_TIME
            response = np.abs(distance[early]).max(axis=0) if early.any() else np.zeros(3)
            entry["response_deviation_m"] = _per_axis(response)
            # The window lasts until the next pulse's onset (its first tick) or the last tick.
            end = float(log.time[stop]) if stop < len(log) else float(log.time[-1])
            entry["recovery_s"] = _recovery(time, distance, pulse.start + pulse.duration, end)
        else:
            error = log.x - log.command.x_des
            window = (log.time >= pulse.start) & (log.time <= pulse.start + pulse.duration + settle)
            if np.any(window):
                onset = error[np.argmax(window)]
                deviation = np.abs(error[window] - onset).max(axis=0)
            else:  # the pulse starts after the run
                deviation = np.zeros(3)
            entry["max_deviation_m"] = _per_axis(deviation)
        entry["saturated_fraction"] = (
            float(np.mean(log.saturated[acting]))
            if log.saturated is not None and acting.any()
            else None
        )
        if ref is not None:
            ref_saturated = None
            if ref.saturated is not None and acting.any():
                offset = int(np.searchsorted(log.time, ref.time[0])) if len(ref) else first
                ticks = np.flatnonzero(acting) - offset
                inside = ticks[(ticks >= 0) & (ticks < len(ref))]
                ref_saturated = float(np.mean(ref.saturated[inside])) if len(inside) else None
            entry["reference_saturated_fraction"] = ref_saturated
        out.append(entry)
    return out


def _recovery(
    time: np.ndarray, distance: np.ndarray, released: float, end: float | None = None
) -> float | None:
    """Seconds from ``released`` until ``|distance|`` (N, 3) is within the radius for good
    (at least :data:`RECOVERY_HOLD`, until ``end`` [s], the window's end, by default the
    last tick), or ``None``."""
    after = time >= released - 1e-9  # the release tick, whatever the rounding of its time
    if not after.any():
        return None
    t = time[after]
    inside = np.linalg.norm(distance[after], axis=1) <= RECOVERY_RADIUS
    outside = np.flatnonzero(~inside)
    # For each tick, until when the EE stays inside: the next outside tick, or the run's end.
    following = np.searchsorted(outside, np.arange(len(t)), side="right")
    stays_until = np.append(t[outside], t[-1] if end is None else end)[following]
    recovered = np.flatnonzero(inside & (stays_until - t >= RECOVERY_HOLD - 1e-9))
    return max(0.0, float(t[recovered[0]] - released)) if len(recovered) else None


def limits(log: TickLog, q_min: np.ndarray, q_max: np.ndarray) -> dict:
    """How close the arm came to its physical limits (WAM runs).

    Returns:
        ``min_joint_margin_rad`` per joint (the smallest distance to either end of its range
        over the run; negative = overrun), ``saturated_fraction`` of the ticks whose torque
        demand was clipped, ``peak_ee_speed_mps`` and ``peak_ee_acceleration_mps2`` (central
        differences of the logged EE velocity).
    """
    if log.q is None or log.saturated is None:
        raise ValueError("limits: a unit-mass log has no joints")
    # min_t (q - q_min) = min_t q - q_min exactly (rounding is monotonic): no (N, 7) temporary.
    margin = np.minimum(log.q.min(axis=0) - q_min, q_max - log.q.max(axis=0))
    return {
        "min_joint_margin_rad": [float(v) for v in margin],
        "saturated_fraction": float(np.mean(log.saturated)),
        **ee_peaks(log),
    }


BLOCK = 1 << 16
"""Ticks per block of the metrics that reduce an (N, 3) series block by block: their
temporaries stay a block's size, not several (N, 3) arrays at the end of a run whose log is
already in memory."""


def ee_peaks(log: TickLog, *, block: int = BLOCK) -> dict:
    """Peak EE speed [m/s] and acceleration [m/s^2] over the run.

    The acceleration is ``np.gradient(log.xd, log.time, axis=0)`` (second-order central
    differences inside, first-order at both ends), evaluated ``block`` ticks at a time with one
    tick of overlap each side: the same formula on the same three samples, so the same values.
    """
    n = len(log)
    speeds, accelerations = [], [0.0] if n == 1 else []
    for start in range(0, n, block):
        stop = min(start + block, n)
        speeds.append(np.linalg.norm(log.xd[start:stop], axis=1).max())
        if n > 1:
            lo, hi = max(start - 1, 0), min(stop + 1, n)
            gradient = np.gradient(log.xd[lo:hi], log.time[lo:hi], axis=0)
            inner = gradient[start - lo : start - lo + stop - start]
            accelerations.append(np.linalg.norm(inner, axis=1).max())
    # np.max, not max(): a NaN anywhere is the peak, as in one reduction over the whole run.
    return {
        "peak_ee_speed_mps": float(np.max(speeds)),
        "peak_ee_acceleration_mps2": float(np.max(accelerations)),
    }


def probe_gains(policy, points: np.ndarray, distances) -> list[dict]:
    """Stiffness and damping diagonals of ``policy`` at probe points (M, 3) [m]."""
    command = policy(np.asarray(points, dtype=float))
    k_P = np.diagonal(command.K_P, axis1=1, axis2=2)
    k_V = np.diagonal(command.K_V, axis1=1, axis2=2)
    return [
        {
            "name": f"p{i + 1}",
            "distance_m": float(d),
            "point_m": [float(v) for v in p],
            "stiffness": _per_axis(kp),
            "damping": _per_axis(kv),
        }
        for i, (d, p, kp, kv) in enumerate(zip(distances, points, k_P, k_V, strict=True))
    ]


HOLD_SETTLED = 0.5
"""[s]: the end of each hold over which :func:`hold_forces` averages; the hand's spring
settles in about three of its decay times, ``2 m / B`` = 0.2 s, after the hand is moved."""


def hold_forces(
    log: TickLog, hold_duration: float, distances, direction, settled: float = HOLD_SETTLED
) -> list[dict]:
    """The force the human applies to the handle while holding the hand at each probe point
    (a run whose hand is held at each point for ``hold_duration`` [s] in turn): per point its
    name and distance [m], the mean force over the last ``settled`` s of its hold (shape (3,)
    [N], task axes), its magnitude, and its component along the probe ``direction`` (3,)
    (positive: leading the bag away from the data).

    Raises:
        ValueError: the log holds no human force (not a WAM run).
    """
    if log.human_force is None:
        raise ValueError("hold_forces: the run logged no human force (not a WAM run)")
    unit = np.asarray(direction, dtype=float)
    unit = unit / np.linalg.norm(unit)
    out = []
    for k, distance in enumerate(distances):
        end = (k + 1) * hold_duration
        ticks = (log.time >= end - settled) & (log.time < end)
        force = log.human_force[ticks].mean(axis=0)
        out.append(
            {
                "name": f"p{k + 1}",
                "distance_m": float(distance),
                "force_N": [float(f) for f in force],
                "magnitude_N": float(np.linalg.norm(force)),
                "along_probe_N": float(force @ unit),
            }
        )
    return out


def human_effort(log: TickLog) -> dict | None:
    """How hard the human works on the bag's handle (WAM runs; ``None`` otherwise).

    From the force the hand applies to the handle, ``F`` (N, 3) [N] (``log.human_force``: the
    constraint force of the hand's grip), the handle's velocity ``v`` and the hand's
    deviation from its intent:

    Returns:
        ``force_rms_N`` (``sqrt(mean |F|^2)``) and ``force_peak_N`` (``max |F|``);
        ``force_rms_per_axis_N``; ``work_positive_J`` (``sum max(F . v, 0) dt``: what the human
        put into the bag) and ``work_net_J`` (``sum F . v dt``: less what the bag gave back);
        ``peak_power_W``; ``deviation_rms_m`` and ``deviation_peak_m`` of the hand from its
        intent (zeros for a rigid hand). ``dt`` is each tick's length, the last tick's the one
        before it.
    """
    if log.human_force is None or log.handle_velocity is None or log.hand_grip is None:
        return None
    force, n = log.human_force, len(log)
    dt = np.diff(log.time, append=2.0 * log.time[-1] - log.time[-2]) if n > 1 else np.zeros(n)
    power = np.einsum("ij,ij->i", force, log.handle_velocity)
    magnitude = np.linalg.norm(force, axis=1)
    deviation = np.linalg.norm(log.hand_grip - log.hand, axis=1)
    return {
        "force_rms_N": float(np.sqrt(np.mean(magnitude**2))),
        "force_peak_N": float(magnitude.max()),
        "force_rms_per_axis_N": _per_axis(np.sqrt(np.mean(force**2, axis=0))),
        "work_positive_J": float(np.sum(np.clip(power, 0.0, None) * dt)),
        "work_net_J": float(np.sum(power * dt)),
        "peak_power_W": float(np.abs(power).max()),
        "deviation_rms_m": float(np.sqrt(np.mean(deviation**2))),
        "deviation_peak_m": float(deviation.max()),
    }


def tracker_faults(time: np.ndarray, tracked: np.ndarray, sensor) -> dict:
    """What the scenario's tracker faults did, from the tracked hand (N, 3) [m] at the ticks
    ``time`` (N,) [s] and the scenario's ``sensor`` table
    (:class:`~wam_mic.experiments.scenario.SensorConfig`).

    Returns:
        ``lost_ticks`` (ticks without a valid sample, NaN) and ``unconfigured_lost_ticks``
        (those outside every configured dropout: none, unless something else broke the
        tracker); per dropout ``start_s``, ``duration_s``, its ``lost_ticks`` and
        ``compliant_s``, the time at the far-field gains once the ``loss_ramp`` is over; per
        freeze ``start_s``, ``duration_s`` and ``hold_time_s``, the time the tracker repeated
        its last sample; ``loss_ramp_s``, ``outliers``.
    """
    lost = ~np.all(np.isfinite(tracked), axis=1)
    dt = float(time[1] - time[0]) if len(time) > 1 else 0.0
    configured = np.zeros(len(time), dtype=bool)
    dropouts = []
    for window in sensor.dropouts:
        inside = window.covers(time)
        configured |= inside
        ticks = int(np.sum(lost & inside))
        dropouts.append(
            {
                "start_s": float(window.start),
                "duration_s": float(window.duration),
                "lost_ticks": ticks,
                "compliant_s": max(0.0, ticks * dt - sensor.loss_ramp),
            }
        )
    freezes = [
        {
            "start_s": float(window.start),
            "duration_s": float(window.duration),
            "hold_time_s": float(np.sum(window.covers(time)) * dt),
        }
        for window in sensor.freezes
    ]
    return {
        "lost_ticks": int(lost.sum()),
        "unconfigured_lost_ticks": int(np.sum(lost & ~configured)),
        "dropouts": dropouts,
        "freezes": freezes,
        "loss_ramp_s": float(sensor.loss_ramp),
        "outliers": len(sensor.outliers),
    }


def non_finite_ticks(log: TickLog) -> int:
    """Ticks in which the simulated state is not finite: the EE (``x``, ``xd``) and, on the
    WAM, the joints (``q``, ``qd``) and torques."""
    bad = ~(np.all(np.isfinite(log.x), axis=1) & np.all(np.isfinite(log.xd), axis=1))
    for values in (log.q, log.qd, log.tau):
        if values is not None:
            bad |= ~np.all(np.isfinite(values), axis=1)
    return int(bad.sum())


JOINT_OVERRUN = 0.02
"""[rad]: a joint past its range by more than this has gone through a hard stop."""

SATURATED_MOST = 0.5
"""Share of a run's ticks with a clipped torque demand beyond which it is degraded: the arm
then did not do what the impedance commanded (a push saturates for its pulse, a fraction
of the run; a law that chatters between the limits, nearly every tick)."""


def non_finite_entries(value, path: str = "") -> list[str]:
    """The dotted paths of the non-finite numbers in a summary (a dict of dicts, lists and
    scalars): none in a run that went right, where a number that cannot be measured is
    ``None``."""
    if isinstance(value, dict):
        return [
            e
            for k, v in value.items()
            for e in non_finite_entries(v, f"{path}.{k}" if path else str(k))
        ]
    if isinstance(value, (list, tuple)):
        return [e for i, v in enumerate(value) for e in non_finite_entries(v, f"{path}[{i}]")]
    if isinstance(value, (float, np.floating)) and not np.isfinite(value):
        return [path]
    return []


def status(summary: dict) -> tuple[str, list[str]]:
    """``"ok"`` or ``"degraded"``, and why: what happened that the scenario did not ask for.

    Degraded: a joint past its range by more than :data:`JOINT_OVERRUN`, torques saturated
    on more than :data:`SATURATED_MOST` of the ticks, a MuJoCo warning (a
    reset or an unstable simulation), ticks in which the controller fell back to gravity
    compensation, a non-finite state (the simulation diverged) or a summary number that is
    not finite (a quantity overflowed), tracker samples lost outside every configured
    dropout, commands of a plug-in policy that its check replaced
    (:class:`~wam_mic.policy.plugin.CheckedPolicy`). What the scenario configured
    (dropouts, freezes, outliers, noise, pushes) is
    reported in the summary (``tracker``, ``perturbations``) and leaves the run ``"ok"``.
    """
    reasons = []
    non_finite = summary.get("non_finite_ticks", 0)
    if non_finite:
        reasons.append(f"the state was not finite for {non_finite} ticks (the simulation diverged)")
    overflowed = non_finite_entries(summary)
    if overflowed:
        more = f" and {len(overflowed) - 1} more" if len(overflowed) > 1 else ""
        reasons.append(f"{overflowed[0]}{more} not finite (a quantity overflowed)")
    margins = (summary.get("limits") or {}).get("min_joint_margin_rad") or []
    for j, margin in enumerate(margins):
        if margin < -JOINT_OVERRUN:
            reasons.append(f"joint {j + 1} overran its range by {-margin:.3f} rad")
    unasked = (summary.get("tracker") or {}).get("unconfigured_lost_ticks", 0)
    if unasked:
        reasons.append(f"tracker lost for {unasked} ticks outside the configured dropouts")
    saturated = (summary.get("limits") or {}).get("saturated_fraction")
    if saturated is not None and saturated > SATURATED_MOST:
        reasons.append(
            f"torques saturated on {saturated:.1%} of the ticks: the arm did not do what the "
            "impedance commanded"
        )
    fallback = summary.get("controller_fallback_ticks", 0)
    if fallback:
        reasons.append(f"controller fell back to gravity compensation for {fallback} ticks")
    for name, count in (summary.get("mujoco_warnings") or {}).items():
        reasons.append(f"MuJoCo warning {name} x{count}")
    plugin = summary.get("policy_plugin") or {}
    if plugin.get("invalid_commands"):
        reasons.append(
            f"policy {plugin.get('entry')} returned {plugin['invalid_commands']} invalid "
            f"commands (first: {plugin.get('first_invalid')}); the fallback, zero gains, "
            "took their place"
        )
    return ("ok" if not reasons else "degraded"), reasons
