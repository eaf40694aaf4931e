"""Run a scenario end to end: learn the policy, simulate, summarise, write the outputs."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import platform
import time as _time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from wam_mic import _reuse, _validate
from wam_mic.assets import portable_path
from wam_mic.demos.format import Demonstration, load_demonstration
from wam_mic.errors import InputError
from wam_mic.experiments import metrics
from wam_mic.experiments.scenario import PolicyConfig, Scenario, check_timing
from wam_mic.policy.baselines import ConstantPolicy, VarianceThresholdPolicy
from wam_mic.policy.command import ImpedanceCommand
from wam_mic.policy.gmr_mic import GMRPolicy
from wam_mic.policy.multirate import SampledPolicy
from wam_mic.policy.plugin import CheckedPolicy, build_plugin
from wam_mic.policy.protocol import CommandSource
from wam_mic.policy.tracking_loss import TrackingLossGuard
from wam_mic.policy.uncertainty_aware import UncertaintyAwarePolicy
from wam_mic.safety.passivity import GainShaper
from wam_mic.sensing import Tracker
from wam_mic.sim.log import TickLog
from wam_mic.sim.playback import HandPlayback
from wam_mic.sim.pointmass import simulate_pointmass
from wam_mic.storage import write_text

if TYPE_CHECKING:
    from wam_mic.sim.loop import Monitor
    from wam_mic.sim.scene import Scene

Progress = Callable[[float], None]
"""Called with the fraction of the run done, in [0, 1]."""

MAX_TICKS = 2_000_000
"""Default bound on a run's ticks (2000 s at 1 kHz): its per-tick log takes about
:data:`LOG_BYTES_PER_TICK` bytes, 1.44 GB at the bound. ``run(max_ticks=None)`` (the CLI's
``--allow-long``) lifts it."""

LOG_BYTES_PER_TICK = 8 * 90
"""Float64 values logged per WAM tick: q, qd, tau (7 each), x, xd, u, f_ext, hand, the hand's
grip, the human's force, the handle's velocity (3 each), the bag's pose (7) and velocity (6),
the command's x_des, xd_des (3 each), K_P, K_V (9 each), variance (6), energy (3),
saturation."""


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
    policy: CommandSource
    """The policy that drove the run (a plug-in behind its
    :class:`~wam_mic.policy.plugin.CheckedPolicy`)."""
    probe_points: np.ndarray
    """The uncertainty probe points p1, p2, ... (K, 3), [m]."""
    summary: dict
    """The content of ``summary.json``."""
    scene: Scene | None = None
    """The MuJoCo scene the WAM ran in (``None`` for the unit mass): what a review replays
    the log in, without building its own."""
    injected_power: np.ndarray | None = None
    """Power the time-varying stiffness injected at each tick, shape (N,), [W/kg]
    (:class:`wam_mic.safety.GainShaper`)."""
    tank_level: np.ndarray | None = None
    """The energy tank's level after each tick, shape (N,), [J/kg]; NaN without a tank."""
    unperturbed: TickLog | None = None
    """The same run without its perturbations (``None`` if it has none, or if the run was
    asked not to simulate it: ``run(unperturbed=False)``): the reference the
    figures draw beside the perturbed run. Each pulse's numbers are read against its own
    counterfactual instead (``log.counterfactuals``)."""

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
    used = demos[: scenario.demonstrations.gp_uses]
    policy = UncertaintyAwarePolicy(scenario.policy.gp_parameters())
    return policy.fit(
        np.vstack([d.hand for d in used]),
        np.vstack([d.x for d in used]),
        np.vstack([d.xd for d in used]),
        optimize=scenario.policy.optimize,
    )


def gmm_policy(scenario: Scenario, demos, gp: UncertaintyAwarePolicy | None = None) -> GMRPolicy:
    """The GMM/GMR baseline, fitted on all the scenario's demonstrations.

    Its constant ``R`` is the mean of the proposed policy's ``R_t = lambda_R E_t^-1`` over the
    GP's demonstration(s), so both policies are compared at the same effort near the data.
    """
    gp = gp or gp_policy(scenario, demos)
    used = demos[: scenario.demonstrations.gp_uses]
    _, R_t = gp.penalties(np.vstack([d.hand for d in used]))
    baseline = GMRPolicy(scenario.policy.gmr_parameters())
    return baseline.fit(
        [d.hand for d in demos],
        [d.x for d in demos],
        [d.xd for d in demos],
        n_components=scenario.policy.n_components,
        seed=scenario.seed,
        R=R_t.mean(axis=0),
    )


def build_policy(scenario: Scenario, demos, gp: UncertaintyAwarePolicy | None = None):
    """The policy the scenario selects, fitted on its demonstrations; ``gp``, the proposed
    policy already fitted on them, is reused by the policies built on it (the GMM's ``R``,
    the baselines' desired state, a plug-in's fallback).

    Raises:
        InputError: the policy cannot be built or fitted; a plug-in's message names its
            ``entry`` (:func:`wam_mic.policy.plugin.build_plugin`).
    """
    kind = scenario.policy.kind
    if kind == "gp":
        return gp or gp_policy(scenario, demos)
    if kind == "gmm":
        return gmm_policy(scenario, demos, gp)
    gp = gp or gp_policy(scenario, demos)
    p = scenario.policy
    if kind == "constant":
        return ConstantPolicy(gp, p.stiffness, p.damping)
    if kind == "variance_threshold":
        return VarianceThresholdPolicy(gp, p.stiffness, p.variance_threshold)
    plugin, path = build_plugin(p.entry, p.params, scenario.base_dir, demos)
    return CheckedPolicy(plugin, hold=gp.gp.prior_mean[:3], source=path)


def tracker(scenario: Scenario) -> Tracker:
    """The scenario's hand tracker (``[sensor]``, a :class:`Tracker` itself)."""
    return scenario.sensor


def stochastic(scenario: Scenario) -> bool:
    """Whether the scenario's ``seed`` changes its result.

    What is random in a run, all of it drawn from generators seeded by ``seed``: the hand
    tracker's noise (``sensor.noise_std``). The GMM baseline's EM starts from the
    demonstrations' time-based split, which is deterministic, so it draws nothing.
    """
    return tracker(scenario).stochastic


def random_streams(seed: int) -> dict[str, np.random.Generator]:
    """One independent generator per random consumer of a run, all from ``seed``
    (:class:`numpy.random.SeedSequence` spawning): adding a consumer leaves the others'
    draws unchanged."""
    names = ("tracker",)
    children = np.random.SeedSequence(seed).spawn(len(names))
    return {name: np.random.default_rng(child) for name, child in zip(names, children, strict=True)}


def far_field_command(gp: UncertaintyAwarePolicy) -> ImpedanceCommand:
    """The GP policy's command far from all data (its prior on impedance), held at the prior
    mean: what the robot becomes when it cannot trust its input."""
    k_P, k_V = gp.far_field_gains()
    p = gp.parameters
    prior = gp.gp.prior_mean
    return ImpedanceCommand(
        x_des=prior[:3].copy(),
        xd_des=np.zeros(3),
        K_P=np.diag(k_P),
        K_V=np.diag(k_V),
        variance=np.full(6, p.signal_variance),
        energy=prior[3:] ** 2 + p.lambda_E,
    )


def scene_config(scenario: Scenario):
    """The :class:`~wam_mic.sim.scene.SceneConfig` of a WAM scenario's plant (imports MuJoCo)."""
    from wam_mic.sim.scene import SceneConfig

    plant = scenario.plant
    return SceneConfig(
        robot=plant.robot,
        timestep=plant.dt,
        bag_mass=plant.bag_mass,
        human_holds_bag=plant.human_holds_bag,
        hand_impedance=scenario.human.impedance(),
    )


def _hand(scenario: Scenario, reference: Demonstration, points: np.ndarray) -> HandPlayback:
    if scenario.hand.kind == "hold":
        return HandPlayback.held_at_each(
            points, scenario.hand.hold_duration, ramp=scenario.hand.ramp
        )
    return HandPlayback(reference.time, reference.hand)


def played_back(demo: Demonstration) -> Demonstration:
    """``demo`` on the run's clock: a run plays its demonstration back from t = 0, so the
    reference it is measured against starts at 0 too, whatever time the file starts at."""
    if demo.time[0] == 0.0:
        return demo
    return dataclasses.replace(demo, time=demo.time - demo.time[0])


VERSIONED = ("wam_mic", "mujoco", "pin", "numpy", "scipy", "scikit-learn", "rerun-sdk")
"""The distributions whose versions every summary records."""


def versions() -> dict[str, str | None]:
    """Versions of Python and of :data:`VERSIONED` (``None`` if one is not installed)."""
    from importlib import metadata

    out: dict[str, str | None] = {"python": platform.python_version()}
    for name in VERSIONED:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def sha256(path: Path) -> str:
    """Hex SHA-256 of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as stream:
        for block in iter(lambda: stream.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def run(
    scenario: Scenario,
    *,
    seed: int | None = None,
    progress: Progress | None = None,
    monitor: Monitor | None = None,
    planned: Callable[[float, int], None] | None = None,
    max_ticks: int | None = MAX_TICKS,
    unperturbed: bool = True,
) -> RunResult:
    """Run ``scenario``; ``seed`` overrides the scenario's; ``monitor`` watches a WAM run as it
    goes (see :func:`wam_mic.sim.loop.simulate_arm`; a unit-mass run takes none).

    ``planned(duration, ticks)`` is called once the run's length is known, before it is
    simulated. ``max_ticks`` bounds the run's ticks (``None``: no bound).
    ``unperturbed``: also simulate the run without its pulses (:attr:`RunResult.unperturbed`,
    which only the figures draw); ``False`` leaves it ``None`` and saves a second simulation
    of a perturbed run. The summary is the same either way: no number of it reads the twin
    (each pulse is read against its own counterfactual), and it is made before the twin is
    simulated.

    Raises:
        InputError: ``seed`` is not in 0..2**63 - 1; a demonstration file is missing or
            invalid; the policy cannot be fitted to them (the message names the
            ``policy`` key); a pulse or tracker fault does not act within the run
            (:func:`~wam_mic.experiments.scenario.check_timing`); the run is shorter than
            one tick or would pass ``max_ticks``. All of it before anything is simulated.
    """
    if seed is not None:
        scenario = dataclasses.replace(scenario, seed=_validate.seed(seed, "seed"))
    seed = scenario.seed
    demos = tuple(load_demonstration(path) for path in scenario.demonstration_paths())
    reference = played_back(demos[scenario.demonstrations.playback])
    points = probe_points(scenario)
    source = scenario.source or scenario.name
    n_samples = sum(len(d) for d in demos)
    fits_gmm = scenario.policy.kind == "gmm" or scenario.uncertainty.compare_baseline
    if fits_gmm and scenario.policy.n_components > n_samples:
        raise InputError(
            f"{source}: policy.n_components: {scenario.policy.n_components} Gaussians for "
            f"the {n_samples} samples of the demonstrations; at most one per sample"
        )
    try:
        gp = gp_policy(scenario, demos)
        policy = build_policy(scenario, demos, gp)
        # The uncertainty probe, the baseline fitted for it included, before simulating: a
        # policy that cannot be fitted or probed fails the run before it costs anything.
        probed: dict[str, CommandSource] = {scenario.policy.kind: policy}
        if scenario.uncertainty.compare_baseline:
            probed["gp"] = gp
            if "gmm" not in probed:
                probed["gmm"] = gmm_policy(scenario, demos, gp)
        distances = scenario.uncertainty.distances
        probes = {kind: metrics.probe_gains(p, points, distances) for kind, p in probed.items()}
    except InputError as exc:
        raise _policy_error(source, exc) from None
    hand = _hand(scenario, reference, points)
    pulses = [p.pulse() for p in scenario.perturbations]
    dt = scenario.plant.dt
    duration = hand.duration if scenario.duration is None else scenario.duration
    _check_fits(scenario, duration, dt, max_ticks)
    _check_tick_stable(scenario, policy, hand, duration)
    ticks = np.arange(round(duration / dt) + 1) * dt
    if planned is not None:
        planned(float(ticks[-1]), len(ticks))
    tracked = tracker(scenario).track(ticks, hand, random_streams(seed)["tracker"])
    far_field = far_field_command(gp)
    scene = None
    if scenario.plant.kind == "arm":
        # Imported here, before the clock starts: the unit-mass runs need neither MuJoCo nor
        # Pinocchio, and a first run's imports are not its simulation's wall time.
        from wam_mic.control.impedance import ControllerConfig, ControlMode, impedance_config
        from wam_mic.robot import ArmModel
        from wam_mic.sim.loop import ArmRunConfig, simulate_arm
        from wam_mic.sim.scene import build_scene

        # The scene of one config, compiled once in a process that runs many (a sweep
        # worker, wam_mic._reuse): nothing writes its model; each simulation makes its data.
        config = scene_config(scenario)
        scene = _reuse.reuse("scene", config, lambda: build_scene(config), keep=2)
        robot = ArmModel(scene.robot)
        controller = ControllerConfig()
        if ControlMode(scenario.plant.compensation) is ControlMode.IMPEDANCE:
            # The orientation gains per unit inertia made physical for this arm at home.
            state = robot.state(robot.q_home, np.zeros(robot.n_joints))
            controller = impedance_config(controller, state.J, state.M)

    def simulate(pulses, progress=None, monitor=None, counterfactuals=False):
        every = round(1.0 / (scenario.policy.rate * dt))
        guarded = TrackingLossGuard(
            policy, far_field, loss_ramp=scenario.sensor.loss_ramp, dt=every * dt
        )
        sampled = SampledPolicy(guarded, every=every, dt=dt)
        shaper = GainShaper(scenario.safety, dt, len(ticks))
        common = dict(
            duration=duration,
            perturbations=pulses,
            tracked=tracked,
            progress=progress,
            shaper=shaper,
            counterfactuals=counterfactuals,
        )
        if scene is None:
            return simulate_pointmass(sampled, hand, dt=dt, **common), guarded, shaper
        log = simulate_arm(
            sampled,
            hand,
            scene=scene,
            robot=robot,
            config=ArmRunConfig(controller=controller),
            monitor=monitor,
            **common,
        )
        return log, guarded, shaper

    started = _time.perf_counter()
    # Each pulse's counterfactual too (its response is read against it), in the wall time.
    log, _, shaper = simulate(pulses, progress, monitor, counterfactuals=bool(pulses))
    wall_time = _time.perf_counter() - started
    summary = _summary(scenario, seed, log, reference, probes, pulses, wall_time)
    held = scenario.plant.human_holds_bag and scenario.hand.kind == "hold"
    if summary["human"] is not None and held:
        # The force the human needs to lead the bag to each probe point and keep it there.
        probe = scenario.uncertainty
        summary["human"]["holds"] = metrics.hold_forces(
            log, scenario.hand.hold_duration, probe.distances, probe.direction
        )
    summary["tracker"] = metrics.tracker_faults(ticks, tracked, scenario.sensor)
    summary["passivity"] = {
        "injected_energy_J_per_kg": shaper.injected_energy(),
        "net_injected_energy_J_per_kg": shaper.net_injected_energy(),
        "peak_injected_power_W_per_kg": float(shaper.power.max()),
        "tank_min_J_per_kg": None if not scenario.safety.energy_tank else float(shaper.tank.min()),
    }
    if scene is not None:
        summary["mujoco_warnings"] = dict(log.mujoco_warnings or {})
        summary["controller_fallback_ticks"] = int(np.sum(log.fallback))
        q_range = scene.model.jnt_range[: log.q.shape[1]]
        summary["limits"] = metrics.limits(log, q_range[:, 0], q_range[:, 1])
    else:
        summary["limits"] = metrics.ee_peaks(log)
    summary["non_finite_ticks"] = metrics.non_finite_ticks(log)
    if isinstance(policy, CheckedPolicy):
        summary["policy_plugin"] = _plugin_facts(scenario, policy)
    summary["status"], summary["status_reasons"] = metrics.status(summary)
    # The same run without its pulses, once: what the figures draw beside the perturbed run.
    twin = simulate([])[0] if pulses and unperturbed else None
    return RunResult(
        scenario,
        log,
        reference,
        demos,
        policy,
        points,
        summary,
        scene,
        injected_power=shaper.power,
        tank_level=shaper.tank,
        unperturbed=twin,
    )


def _plugin_facts(scenario: Scenario, policy: CheckedPolicy) -> dict:
    """What the summary records of a plug-in: its entry, its file (as outputs name files,
    never absolute; ``None`` for a module without one) and that file's SHA-256, and the
    commands its check replaced (over every query of the run: the probes, the stability
    check, the run and its counterfactuals; not the unperturbed twin, simulated after the
    summary is made, so that the count is the same whether it is simulated or not)."""
    path = policy.source
    return {
        "entry": scenario.policy.entry,
        "file": None if path is None else portable_path(path, scenario.base_dir),
        "sha256": None if path is None or not path.is_file() else sha256(path),
        "invalid_commands": policy.faults,
        "first_invalid": policy.first_fault,
    }


def _check_fits(scenario: Scenario, duration: float, dt: float, max_ticks: int | None) -> None:
    """Raise :class:`InputError` for a run of ``duration`` [s] that is shorter than one step,
    past 2**53 ticks (where tick counts stop being exact doubles) or past ``max_ticks``, or
    in which a pulse or tracker fault does not act
    (:func:`~wam_mic.experiments.scenario.check_timing`, which the scenario's loader already
    ran when the scenario fixes the duration; here the duration may be the demonstration's).
    """
    source = scenario.source or scenario.name
    ratio = duration / dt
    if not ratio < 2.0**53:
        raise InputError(
            f"{source}: duration / plant.dt: {ratio:.3g} ticks, past 2**53, where tick counts "
            "stop being exact doubles"
        )
    n_ticks = round(ratio) + 1
    if n_ticks < 2:
        raise InputError(
            f"{source}: duration: the run's {duration:g} s (the played-back hand's) is "
            f"shorter than one step of plant.dt = {dt:g} s"
        )
    if max_ticks is not None and n_ticks > max_ticks:
        gigabytes = n_ticks * LOG_BYTES_PER_TICK / 1e9
        raise InputError(
            f"{source}: duration / plant.dt: {n_ticks:,} ticks (log about {gigabytes:.3g} GB) "
            f"pass the bound of {max_ticks:,}; --allow-long lifts it"
        )
    check_timing(scenario, duration)


STABILITY_SAMPLES = 256
"""How many evenly spaced times of the run :func:`_check_tick_stable` queries the policy at."""


def _check_tick_stable(scenario: Scenario, policy, hand: HandPlayback, duration: float) -> None:
    """Raise :class:`InputError` naming ``policy.lambda_R`` if, on a unit-mass plant, the
    policy commands a damping ``k_V`` of at least ``2 / plant.dt`` along the hand's path.

    A unit mass under gains held over a tick is unstable from ``k_V dt = 2`` on, whatever
    ``k_P`` (Jury's test, :func:`~wam_mic.experiments.scenario.lambda_R_min_for_tick`; for
    matrix gains per eigenvalue of ``K_V``, exact when ``K_P`` and ``K_V`` share their
    eigenvectors, as the GP policy's diagonal gains do): the run would diverge to inf and
    NaN within a few ticks. The scenario's loader refuses a ``lambda_R`` for which every gain
    the policy can command is so; this checks the gains the data give, at
    :data:`STABILITY_SAMPLES` times of the true hand's path (a run's tracker adds to it at
    most its noise and faults), before simulating. The gains scale as ``lambda_R^-1/2``.
    """
    plant = scenario.plant
    if not plant.unit_mass:
        return  # the tick's bound is on k_V / mass: the WAM's own inertia under "impedance"
    times = np.linspace(0.0, duration, STABILITY_SAMPLES)
    K_V = policy(hand(times)).K_V
    rates = np.abs(np.linalg.eigvals(K_V)).max(axis=1)
    worst = int(np.argmax(rates))
    if not rates[worst] * plant.dt < 2.0:
        p = scenario.policy
        if p.kind in ("gp", "gmm"):
            key, hint = f"lambda_R: {p.lambda_R:g}", "; the gains fall as lambda_R^-1/2"
        elif p.kind == "python":
            key, hint = f"entry: {p.entry!r}", ""
        else:  # the baselines' damping: given, or 2 sqrt(k_P)
            key, hint = f"{'damping' if p.damping is not None else 'stiffness'}", ""
        raise InputError(
            f"{scenario.source or scenario.name}: policy.{key} gives a "
            f"damping of {rates[worst]:.3g} 1/s at t = {times[worst]:.3g} s of the hand's "
            f"path, past the {2.0 / plant.dt:g} 1/s (2 / plant.dt) at which a unit mass's "
            f"tick is unstable{hint}"
        )


_RENAMED = {"method": "gp_method"}
"""The GP's argument names that the scenario's ``[policy]`` spells otherwise."""


def _policy_error(source: str, exc: InputError) -> InputError:
    """``exc``, raised while fitting the policy, as an error naming the scenario file and its
    ``policy.KEY`` when the message starts with a policy parameter's name."""
    key, _, rest = str(exc).partition(":")
    key = _RENAMED.get(key, key)
    if rest and key in {f.name for f in dataclasses.fields(PolicyConfig)}:
        return InputError(f"{source}: policy.{key}:{rest}")
    return InputError(f"{source}: policy: {exc}")


def _summary(scenario, seed, log, reference, probes, pulses, wall_time) -> dict:
    simulated = float(log.time[-1] - log.time[0])
    summary = {
        "scenario": scenario.name,
        "description": scenario.description,
        "seed": seed,
        "stochastic": stochastic(scenario),
        "parameters": scenario.to_dict(),
        "demonstrations": [
            {"path": portable_path(p, scenario.base_dir), "sha256": sha256(p)}
            for p in scenario.demonstration_paths()
        ],
        "versions": versions(),
        "ticks": len(log),
        "tracking": metrics.tracking(log, reference) if scenario.hand.kind == "playback" else None,
        "gains": metrics.gain_peaks(log),
        "perturbations": metrics.perturbation_responses(log, pulses, log.counterfactuals),
        "human": metrics.human_effort(log),
        "uncertainty": {"points": probes},
        "torques": None
        if log.tau is None
        else {
            # max |tau| = max(max tau, -min tau), exactly: no (N, 7) temporary.
            "max_abs_Nm": [float(v) for v in np.maximum(log.tau.max(0), -log.tau.min(0))],
            "limit_Nm": [float(v) for v in log.tau_max],
            "saturated_fraction": float(np.mean(log.saturated)),
        },
        "wall_time_s": wall_time,
        "simulated_time_s": simulated,
        "real_time_factor": simulated / wall_time if wall_time > 0 else None,
    }
    return summary


def write_outputs(result: RunResult, out_dir: str | os.PathLike) -> Path:
    """Write ``summary.json`` and the resolved ``scenario.toml`` (which reproduces the run:
    ``wam-mic run OUT/scenario.toml``) into ``out_dir`` (created); return the folder.

    Each file is written whole or not at all (:func:`wam_mic.storage.write_text`).

    Raises:
        StorageError: a write failed (disk full, a file-size limit, permission); the
            message names the file, which is left as it was.
    """
    out_dir = Path(out_dir)
    write_text(out_dir / "scenario.toml", result.scenario.to_toml(out_dir))
    write_text(out_dir / "summary.json", summary_json(result.summary))
    return out_dir


def summary_json(summary: dict) -> str:
    """``summary`` as ``summary.json`` holds it: indented JSON, NumPy arrays and scalars as
    lists and numbers, paths as strings; what the recording shows too. A number that is not
    finite (the overflow of a degraded run) is ``null``: the file stays JSON that any
    reader parses (Python's own ``NaN`` and ``Infinity`` are not JSON).

    Raises:
        TypeError: a value of any other type (a bug: a summary holds nothing else).
    """
    return json.dumps(_plain(summary), indent=2, allow_nan=False) + "\n"


def _plain(value):
    """``value`` with only JSON's types: containers walked, non-finite floats as ``None``."""
    if isinstance(value, dict):
        return {key: _plain(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(item) for item in value]
    if isinstance(value, np.ndarray | np.generic):
        return _plain(value.tolist())
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if value is None or isinstance(value, str | int):  # bool is an int
        return value
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON-serialisable: {type(value).__name__}")
