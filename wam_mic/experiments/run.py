"""Run a scenario end to end: learn the policy, simulate, summarise, write the outputs."""

from __future__ import annotations

import dataclasses
import json
import os
import time as _time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from wam_mic.demos.format import Demonstration, load_demonstration
from wam_mic.experiments import metrics
from wam_mic.experiments.scenario import Scenario
from wam_mic.policy.gmr_mic import GMRParameters, GMRPolicy
from wam_mic.policy.uncertainty_aware import UncertaintyAwareParameters, UncertaintyAwarePolicy
from wam_mic.sim.log import TickLog
from wam_mic.sim.playback import ForcePulse, HandPlayback
from wam_mic.sim.pointmass import simulate_pointmass

Progress = Callable[[float], None]
"""Called with the fraction of the run done, in [0, 1]."""


@dataclass(frozen=True)
class RunResult:
    """Everything a run produced."""

    scenario: Scenario
    """The scenario as run (its ``seed`` the one used)."""
    log: TickLog
    """The per-tick record."""
    reference: Demonstration
    """The demonstration whose hand is played back and whose EE path is the reference."""
    demonstrations: tuple[Demonstration, ...]
    policy: object
    """The policy that drove the run."""
    probe_points: np.ndarray
    """The uncertainty probe points p1, p2, ... (K, 3), [m]."""
    summary: dict
    """The content of ``summary.json``."""

    @property
    def seed(self) -> int:
        """The seed the run used."""
        return self.scenario.seed


def probe_points(scenario: Scenario) -> np.ndarray:
    """The points p_k = origin + d_k * direction / |direction|, shape (K, 3), [m]."""
    probe = scenario.uncertainty
    direction = np.asarray(probe.direction, dtype=float)
    direction /= np.linalg.norm(direction)
    return np.asarray(probe.origin) + np.outer(probe.distances, direction)


def gp_policy(scenario: Scenario, demos) -> UncertaintyAwarePolicy:
    """The proposed policy, fitted on the first ``demonstrations.gp_uses`` demonstrations."""
    p = scenario.policy
    parameters = UncertaintyAwareParameters(
        lambda_R=p.lambda_R,
        lambda_E=p.lambda_E,
        length_scale=p.length_scale,
        signal_variance=p.signal_variance,
        noise_variance=p.noise_variance,
        mean=p.mean,
    )
    used = demos[: scenario.demonstrations.gp_uses]
    policy = UncertaintyAwarePolicy(parameters)
    return policy.fit(
        np.vstack([d.hand for d in used]),
        np.vstack([d.x for d in used]),
        np.vstack([d.xd for d in used]),
        optimize=p.optimize,
    )


def gmm_policy(scenario: Scenario, demos, gp: UncertaintyAwarePolicy | None = None) -> GMRPolicy:
    """The GMM/GMR baseline, fitted on all the scenario's demonstrations.

    Its constant ``R`` is the mean of the proposed policy's ``R_t = lambda_R E_t^-1`` over the
    GP's demonstration(s), so both policies are compared at the same effort near the data.
    """
    gp = gp or gp_policy(scenario, demos)
    used = demos[: scenario.demonstrations.gp_uses]
    _, R_t = gp.penalties(np.vstack([d.hand for d in used]))
    p = scenario.policy
    baseline = GMRPolicy(GMRParameters(lambda_R=p.lambda_R, lambda_E=p.lambda_E))
    return baseline.fit(
        [d.hand for d in demos],
        [d.x for d in demos],
        [d.xd for d in demos],
        n_components=p.n_components,
        seed=scenario.seed,
        R=R_t.mean(axis=0),
    )


def build_policy(scenario: Scenario, demos):
    """The policy the scenario selects, fitted on its demonstrations."""
    if scenario.policy.kind == "gp":
        return gp_policy(scenario, demos)
    return gmm_policy(scenario, demos)


def scene_config(scenario: Scenario):
    """The :class:`~wam_mic.sim.scene.SceneConfig` of a WAM scenario's plant (imports MuJoCo)."""
    from wam_mic.sim.scene import SceneConfig

    plant = scenario.plant
    return SceneConfig(
        timestep=plant.dt, bag_mass=plant.bag_mass, human_holds_bag=plant.human_holds_bag
    )


def _hand(scenario: Scenario, reference: Demonstration, points: np.ndarray) -> HandPlayback:
    if scenario.hand.kind == "hold":
        return HandPlayback.held_at_each(points, scenario.hand.hold_duration)
    return HandPlayback(reference.time - reference.time[0], reference.hand)


def run(
    scenario: Scenario,
    *,
    seed: int | None = None,
    progress: Progress | None = None,
    monitor=None,
) -> RunResult:
    """Run ``scenario``; ``seed`` overrides the scenario's; ``monitor`` watches a WAM run as it
    goes (see :func:`wam_mic.sim.wam.simulate_wam`; a unit-mass run takes none).

    Raises:
        InputError: a demonstration file is missing or invalid.
    """
    if seed is not None:
        scenario = dataclasses.replace(scenario, seed=seed)
    seed = scenario.seed
    demos = tuple(load_demonstration(path) for path in scenario.demonstration_paths())
    reference = demos[scenario.demonstrations.playback]
    points = probe_points(scenario)
    policy = build_policy(scenario, demos)
    hand = _hand(scenario, reference, points)
    pulses = [ForcePulse(p.start, p.duration, np.asarray(p.force)) for p in scenario.perturbations]
    started = _time.perf_counter()
    if scenario.plant.kind == "pointmass":
        log = simulate_pointmass(
            policy, hand, dt=scenario.plant.dt, duration=scenario.duration, perturbations=pulses
        )
        if progress is not None:
            progress(1.0)
    else:
        # Imported here: the unit-mass runs need neither MuJoCo nor Pinocchio.
        from wam_mic.control.impedance import ControlMode
        from wam_mic.sim.scene import build_scene
        from wam_mic.sim.wam import WamRunConfig, simulate_wam

        scene = build_scene(scene_config(scenario))
        log = simulate_wam(
            policy,
            hand,
            scene=scene,
            config=WamRunConfig(mode=ControlMode(scenario.plant.compensation)),
            duration=scenario.duration,
            perturbations=pulses,
            progress=progress,
            monitor=monitor,
        )
    wall_time = _time.perf_counter() - started
    summary = _summary(scenario, seed, log, reference, demos, policy, points, pulses, wall_time)
    return RunResult(scenario, log, reference, demos, policy, points, summary)


def _summary(scenario, seed, log, reference, demos, policy, points, pulses, wall_time) -> dict:
    simulated = float(log.time[-1] - log.time[0])
    distances = scenario.uncertainty.distances
    probes = {scenario.policy.kind: metrics.probe_gains(policy, points, distances)}
    if scenario.uncertainty.compare_baseline:
        other = "gmm" if scenario.policy.kind == "gp" else "gp"
        fitted = (
            gmm_policy(scenario, demos, policy) if other == "gmm" else gp_policy(scenario, demos)
        )
        probes[other] = metrics.probe_gains(fitted, points, distances)
    summary = {
        "scenario": scenario.name,
        "description": scenario.description,
        "seed": seed,
        "parameters": scenario.to_dict(),
        "demonstrations": [str(p) for p in scenario.demonstration_paths()],
        "ticks": len(log),
        "tracking": metrics.tracking(log, reference) if scenario.hand.kind == "playback" else None,
        "gains": metrics.gain_peaks(log),
        "perturbations": metrics.perturbation_responses(log, pulses),
        "uncertainty": {"points": probes},
        "torques": None
        if log.tau is None
        else {
            "max_abs_Nm": [float(v) for v in np.max(np.abs(log.tau), axis=0)],
            "limit_Nm": [float(v) for v in log.tau_max],
            "saturated_fraction": float(np.mean(log.saturated)),
        },
        "wall_time_s": wall_time,
        "simulated_time_s": simulated,
        "real_time_factor": simulated / wall_time if wall_time > 0 else None,
    }
    return summary


def write_outputs(result: RunResult, out_dir: str | os.PathLike) -> Path:
    """Write ``summary.json`` into ``out_dir`` (created), atomically; return the folder."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "summary.json"
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(result.summary, indent=2, default=_jsonable) + "\n", encoding="utf-8")
    os.replace(tmp, path)
    return out_dir


def _jsonable(value):
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON-serialisable: {type(value).__name__}")
