"""Numbers that summarise a run: tracking, gain peaks, perturbation responses, probe gains."""

from __future__ import annotations

import numpy as np

from wam_mic.demos.format import Demonstration
from wam_mic.sim.log import TickLog
from wam_mic.sim.playback import ForcePulse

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


def gain_peaks(log: TickLog) -> dict:
    """Largest stiffness and damping per axis (the diagonals of K_P, K_V) and when they occur."""
    k_P = np.diagonal(log.command.K_P, axis1=1, axis2=2)
    k_V = np.diagonal(log.command.K_V, axis1=1, axis2=2)
    return {
        "max_stiffness": _per_axis(k_P.max(axis=0)),
        "peak_time_s": _per_axis(log.time[np.argmax(k_P, axis=0)]),
        "max_damping": _per_axis(k_V.max(axis=0)),
    }


def perturbation_responses(log: TickLog, pulses, settle: float = 0.5) -> list[dict]:
    """For each pulse, how far it pushed the EE off its desired state, per axis, [m].

    The deviation is the change of the tracking error ``x - x_des`` from its value at the
    pulse's onset, largest while the pulse acts and for ``settle`` seconds after: what the
    push did, without the tracking error (or an earlier push's remains) already there.
    """
    out = []
    error = log.x - log.command.x_des
    for pulse in pulses:
        pulse: ForcePulse
        window = (log.time >= pulse.start) & (log.time <= pulse.start + pulse.duration + settle)
        if np.any(window):
            onset = error[np.argmax(window)]
            deviation = np.abs(error[window] - onset).max(axis=0)
        else:  # the pulse starts after the run
            deviation = np.zeros(3)
        out.append(
            {
                "start_s": float(pulse.start),
                "duration_s": float(pulse.duration),
                "force_N": [float(f) for f in pulse.force],
                "max_deviation_m": _per_axis(deviation),
            }
        )
    return out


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
