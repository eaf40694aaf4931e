"""Scenarios: TOML files read into frozen dataclasses, every key checked.

A scenario names the plant (the paper's unit mass or the simulated WAM), the policy (the
proposed GP policy or the GMM/GMR baseline) with all its parameters, the demonstrations it
learns from, how the human hand moves during the run, the perturbations, and the points at
which the gains are probed for uncertainty. Paths inside a scenario are relative to its file.
An unknown key is an error that names it and lists the valid keys.
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from types import UnionType
from typing import Any, Literal, Union, get_args, get_origin, get_type_hints

import numpy as np
import tomli_w

from wam_mic import _validate
from wam_mic.assets import SCENARIOS_ENV, bundled_dir, portable_path, resolve_path, scenario_dirs
from wam_mic.demos.format import demonstration_duration
from wam_mic.demos.synthetic import DEMONSTRATED_POINT
from wam_mic.errors import InputError
from wam_mic.learning.hyperparameters import Method
from wam_mic.policy.parameters import N_COMPONENTS, GMRParameters, UncertaintyAwareParameters
from wam_mic.policy.plugin import entry_file
from wam_mic.safety.passivity import SafetyConfig
from wam_mic.sensing.tracker import Tracker
from wam_mic.sim.hand import HandImpedance
from wam_mic.sim.playback import ForcePulse
from wam_mic.sim.scene.config import SceneConfig

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib


def _bundled_scenarios_dir() -> Path:
    return bundled_dir("scenarios")


def _default(cls: type, name: str) -> Any:
    """The default of the field ``name`` of the dataclass ``cls``: what a table's key takes
    from the library class that defines it."""
    return next(f.default for f in dataclasses.fields(cls) if f.name == name)


@dataclass(frozen=True)
class PlantConfig:
    """What the policy controls. An arm's keys ``robot``, ``dt``, ``bag_mass`` and
    ``human_holds_bag`` are :class:`wam_mic.sim.scene.SceneConfig`'s ``robot``, ``timestep``,
    ``bag_mass`` and ``human_holds_bag``: their defaults are read from there, and a plant of
    ``kind = "arm"`` is checked by building that scene's config."""

    kind: Literal["pointmass", "arm", "wam"] = "pointmass"
    """``"pointmass"``: the paper's unit-mass EE (its MATLAB setting); ``"arm"``: the arm
    ``robot`` in MuJoCo. ``"wam"`` is read as ``"arm"`` with ``robot = "wam"`` (its name
    before there were other arms)."""
    robot: str = _default(SceneConfig, "robot")
    """Arm only: the arm, by name (:data:`wam_mic.robot.ROBOTS`: ``"wam"``, ``"panda"``,
    ...)."""
    dt: float = _default(SceneConfig, "timestep")
    """Control and physics tick, [s], in [:data:`DT_MIN`, 0.01]."""
    compensation: Literal["unit_mass", "impedance"] = "unit_mass"
    """Arm only: ``"unit_mass"`` makes the EE behave as the paper's unit mass
    (``F = Lambda u + mu``); ``"impedance"`` applies ``F = u`` directly."""
    bag_mass: float = _default(SceneConfig, "bag_mass")
    """Arm only: mass of the carried bag, [kg]."""
    human_holds_bag: bool = _default(SceneConfig, "human_holds_bag")
    """Arm only: whether the human's hand holds the bag's other handle; ``false`` lets the
    hand move freely (to probe the robot away from the demonstrations)."""

    def __post_init__(self) -> None:
        if self.kind == "wam":
            if self.robot != "wam":
                raise InputError(
                    f"plant.kind: 'wam' is the arm 'wam', not robot = {self.robot!r}; "
                    'write kind = "arm"'
                )
            object.__setattr__(self, "kind", "arm")
        # The scene's own checks of these keys (the arm by name, the bag's mass), whatever
        # the kind: an arm-only key is still refused when it is wrong.
        SceneConfig(robot=self.robot, bag_mass=self.bag_mass, human_holds_bag=self.human_holds_bag)

    @property
    def unit_mass(self) -> bool:
        """Whether the policy's gains act on a unit mass: the point mass, or the arm under
        ``unit_mass`` compensation (where the tick's stability bound on ``k_V`` holds)."""
        return self.kind == "pointmass" or self.compensation == "unit_mass"


def _default_factory(cls: type, name: str) -> Any:
    """The default factory of the field ``name`` of the dataclass ``cls``."""
    return next(f.default_factory for f in dataclasses.fields(cls) if f.name == name)


@dataclass(frozen=True)
class HumanConfig:
    """WAM only: the human partner's arm at the hand, which holds the bag's other handle: the
    demonstration drives the human's intended hand, which pulls the physical hand through
    this spring-damper. The keys are those of :class:`wam_mic.sim.hand.HandImpedance` (where
    the defaults' sources are given, and whose defaults and bounds these are), and
    ``stiffness`` may also be ``"rigid"``."""

    stiffness: float | Literal["rigid"] = _default(HandImpedance, "stiffness")
    """Endpoint stiffness [N/m], or ``"rigid"``: the hand is the intent itself, a mocap body
    that follows the demonstration whatever the bag does (the model before this table)."""
    damping: float = _default(HandImpedance, "damping")
    """Endpoint damping [N s/m] (unused when rigid)."""
    mass: float = _default(HandImpedance, "mass")
    """Effective mass of the arm at the hand [kg] (unused when rigid)."""

    def __post_init__(self) -> None:
        self.impedance()  # HandImpedance's bounds, naming human.<key>

    def impedance(self) -> HandImpedance | None:
        """The hand's :class:`~wam_mic.sim.hand.HandImpedance`, ``None`` when rigid.

        Raises:
            InputError: a value out of range (naming ``human.<key>``).
        """
        if self.stiffness == "rigid":
            return None
        return HandImpedance(float(self.stiffness), self.damping, self.mass)


@dataclass(frozen=True)
class PolicyConfig(UncertaintyAwareParameters):
    """The policy and its parameters (the paper's defaults, Sec. IV-A and IV-D).

    It *is* the proposed policy's :class:`~wam_mic.policy.UncertaintyAwareParameters`
    (``lambda_R``, ``lambda_E``, ``length_scale``, ``signal_variance``, ``noise_variance``,
    ``mean``, ``gp_method``: their defaults, units and bounds are written there once), which
    every kind reads (the baselines' desired state is the GP's; the GMM's ``R`` takes
    ``lambda_R`` and ``lambda_E``), extended by the keys below. Built, it checks each
    field's range (:meth:`~wam_mic.policy.UncertaintyAwareParameters.check_fields`); the
    bounds that join fields, or tables, are checked with the whole scenario: ``lambda_R``
    above :func:`lambda_R_min_for_tick` on a unit-mass plant, then at least
    :func:`~wam_mic.policy.parameters.lambda_R_min` (:meth:`gp_parameters`).
    """

    kind: Literal["gp", "gmm", "constant", "variance_threshold", "python"] = "gp"
    """``"gp"``: the proposed uncertainty-aware policy; ``"gmm"``: the GMM/GMR baseline;
    ``"constant"``: constant gains, ``"variance_threshold"``: ILoSA's stiffness rule, both on
    the GP's desired state (:mod:`wam_mic.policy.baselines`); ``"python"``: a plug-in
    (:attr:`entry`, :mod:`wam_mic.policy.plugin`). docs/policies.md gives each equation."""
    optimize: bool = False
    """Learn the GP hyperparameters by maximum marginal likelihood."""
    gp_method: Method = "low_rank"
    """How the GP predicts: ``"low_rank"`` a pivoted-Cholesky factor on the demonstrated
    inputs that matter to 1e-12 of the signal variance (exactly the prior far away);
    ``"exact"`` the full GP (cubic fit, a query quadratic in the data), the paper's and the
    library's default (:data:`~wam_mic.learning.hyperparameters.METHOD`). A scenario defaults to
    ``"low_rank"``, the one default it does not take from the library, because a query
    must fit in the loop's tick with all five demonstrations, where the exact GP's does not
    (``benchmarks/``); the accuracy bound is stated in :mod:`wam_mic.learning.gp`."""
    n_components: int = N_COMPONENTS
    """GMM only: number of Gaussian components."""
    stiffness: tuple[float, float, float] | Literal["stiff", "soft"] = "stiff"
    """``"constant"`` and ``"variance_threshold"`` only: ``k_P`` per axis [N/m] (per unit mass), > 0
    (the latter's ``k_high``), or a preset: ``"stiff"`` (200, franka_ros's default) or
    ``"soft"`` (the GP policy's far-field gains) (:mod:`wam_mic.policy.baselines`)."""
    damping: tuple[float, float, float] | None = None
    """``"constant"`` only: ``k_V`` per axis [N s/m] (per unit mass), >= 0; by default
    critical damping ``2 sqrt(k_P)`` (a preset's own with a preset)."""
    variance_threshold: float = 0.99
    """``"variance_threshold"`` only: ILoSA's ``theta``, 0 <= theta < 1: the normalised GP
    variance above which the stiffness falls linearly to 0 (ILoSA's default)."""
    entry: str = ""
    """``"python"`` only: the plug-in, ``"file.py:Name"`` (relative to this file) or
    ``"package.module:Name"`` (:mod:`wam_mic.policy.plugin`)."""
    params: dict[str, Any] = field(default_factory=dict)
    """``"python"`` only: keyword arguments of the plug-in's constructor (a TOML table)."""
    rate: float = 1000.0
    """How often the policy is queried, [Hz] (at most the loop's ``1 / plant.dt``, whose
    period it must divide); between queries its command is held, ``x_des`` advancing with
    ``xd_des`` (:class:`wam_mic.policy.multirate.SampledPolicy`). 1000 Hz with a 1 ms tick
    queries every tick, as the paper."""

    def __post_init__(self) -> None:
        """Each field in its range; the joint bounds wait for the scenario's check (see the
        class), so that the plant's tick bound on ``lambda_R``, the stricter one on a
        unit-mass plant, is the one an error names."""
        self.check_fields()

    def gp_parameters(self) -> UncertaintyAwareParameters:
        """The proposed policy's parameters, checked whole: the fields of
        :class:`~wam_mic.policy.UncertaintyAwareParameters` that this holds."""
        names = [f.name for f in dataclasses.fields(UncertaintyAwareParameters)]
        return UncertaintyAwareParameters(**{name: getattr(self, name) for name in names})

    def gmr_parameters(self) -> GMRParameters:
        """The GMM/GMR baseline's parameters: the effort weights; EM's settings are left at
        :class:`~wam_mic.policy.GMRParameters`' defaults."""
        return GMRParameters(lambda_R=self.lambda_R, lambda_E=self.lambda_E)


@dataclass(frozen=True)
class DemonstrationsConfig:
    """Which demonstrations the policy learns from."""

    files: tuple[str, ...] = ("bundled:data/synthetic_transport.npz",)
    """Demonstration files (NPZ or CSV), relative to the scenario file, or
    ``bundled:data/<file>`` for a bundled one."""
    gp_uses: int = 1
    """How many of ``files`` (the first ones) the GP policy learns from; the paper uses one."""
    playback: int = 0
    """Index in ``files`` of the demonstration whose hand motion is played back and whose EE
    path is the reference for tracking errors."""


@dataclass(frozen=True)
class HandConfig:
    """How the human hand moves during the run."""

    kind: Literal["playback", "hold"] = "playback"
    """``"playback"``: replay the demonstrated hand; ``"hold"``: hold it at each of
    :attr:`UncertaintyConfig` 's probe points in turn."""
    hold_duration: float = 2.0
    """``"hold"`` only: time at each probe point, [s]."""
    ramp: float = 0.0
    """``"hold"`` only: time the hand takes to move to the next point, in a straight line at
    constant speed, at the start of that point's ``hold_duration`` [s]; 0: it jumps there."""


@dataclass(frozen=True)
class PerturbationConfig:
    """One external force pulse on the EE (the paper's Fig. 5), a
    :class:`~wam_mic.sim.playback.ForcePulse` (whose bounds these are) as a table; it must
    act within the run (:func:`check_timing`)."""

    start: float
    """Onset, [s]."""
    duration: float = 0.1
    """Length, [s]."""
    force: tuple[float, float, float] = tuple(  # type: ignore[assignment]
        float(f) for f in _default_factory(ForcePulse, "force")()
    )
    """Force in the task frame, [N]."""

    def __post_init__(self) -> None:
        self.pulse()  # ForcePulse's bounds, naming the key

    def pulse(self) -> ForcePulse:
        """The pulse a simulation applies (:class:`~wam_mic.sim.playback.ForcePulse`)."""
        return ForcePulse(self.start, self.duration, np.asarray(self.force))


@dataclass(frozen=True)
class SensorConfig(Tracker):
    """The hand tracker between the human and the policy (:mod:`wam_mic.sensing`): the
    policy reads the tracked hand, the simulated human's hand follows its true path.

    It *is* the :class:`~wam_mic.sensing.tracker.Tracker` (``noise_std`` [m], seeded by the
    scenario's ``seed``; ``latency`` [s]; ``dropouts``, ``freezes``, ``outliers``: their
    defaults and bounds are written there), with what the robot does while it is lost."""

    loss_ramp: float = 0.2
    """While the tracker gives no valid sample, the robot holds its last valid ``x_des`` and
    ramps its gains to the far-field limit over this time, [s]
    (:class:`wam_mic.policy.TrackingLossGuard`)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.loss_ramp >= 0:
            raise InputError(f"loss_ramp: must be >= 0 s, got {self.loss_ramp}")


@dataclass(frozen=True)
class UncertaintyConfig:
    """Where the gains are probed away from the data (Sec. IV-C, Fig. 7)."""

    origin: tuple[float, float, float] = (
        float(DEMONSTRATED_POINT[0]),
        float(DEMONSTRATED_POINT[1]),
        float(DEMONSTRATED_POINT[2]),
    )
    """A demonstrated hand position, [m]: by default the synthetic demonstrations'
    :data:`~wam_mic.demos.DEMONSTRATED_POINT`."""
    direction: tuple[float, float, float] = (-1.0, 0.0, 0.0)
    """Direction of the probe points from ``origin`` (normalised), the paper's -x1."""
    distances: tuple[float, ...] = (0.1, 0.2, 0.5)
    """Distances of p1, p2, p3 from ``origin``, [m]; at least one."""
    compare_baseline: bool = False
    """Also fit the GMM/GMR baseline and probe it at the same points (Fig. 7)."""


@dataclass(frozen=True)
class Scenario:
    """One experiment, as read from a TOML file."""

    name: str
    """Short name, the file's stem by default: the default output folder is
    ``runs/<name>``, so it is a plain file name (:func:`check_name`)."""
    description: str = ""
    """One line: what the scenario shows, and which figure of the paper."""
    seed: int = 0
    """Seed of everything random in the run, 0 to 2**63 - 1
    (:data:`wam_mic._validate.SEED_MAX`)."""
    duration: float | None = None
    """Simulated time, [s], at least ``plant.dt``; by default that of the hand's motion
    (:func:`known_duration`, :func:`run_duration`)."""
    plant: PlantConfig = field(default_factory=PlantConfig)
    human: HumanConfig = field(default_factory=HumanConfig)
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    demonstrations: DemonstrationsConfig = field(default_factory=DemonstrationsConfig)
    hand: HandConfig = field(default_factory=HandConfig)
    perturbations: tuple[PerturbationConfig, ...] = ()
    uncertainty: UncertaintyConfig = field(default_factory=UncertaintyConfig)
    sensor: SensorConfig = field(default_factory=SensorConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    base_dir: Path = field(default_factory=_bundled_scenarios_dir)
    """Folder against which relative paths are resolved (the scenario file's); not a
    parameter, so never recorded (outputs hold no absolute path)."""
    source: str = ""
    """The file it was read from, as given (for error messages); not a parameter."""

    def demonstration_paths(self) -> list[Path]:
        """The demonstration files: ``bundled:REL`` in the bundled scenarios' folder, other
        relative paths against :attr:`base_dir`."""
        return [resolve_path(f, self.base_dir) for f in self.demonstrations.files]

    def to_dict(self) -> dict[str, Any]:
        """All parameters as plain JSON-able data (for ``summary.json``), without
        :attr:`base_dir`; ``None`` (a default left to the run) is kept."""
        data = dataclasses.asdict(self)
        del data["base_dir"], data["source"]
        return data

    def to_toml(self, out_dir: str | os.PathLike) -> str:
        """The scenario as a TOML file that lives in ``out_dir`` and reproduces this one:
        every parameter written out, the demonstration files as ``bundled:REL`` or relative
        to ``out_dir`` (never absolute)."""
        data = _drop_none(self.to_dict())
        data["demonstrations"]["files"] = [
            portable_path(p, Path(out_dir)) for p in self.demonstration_paths()
        ]
        try:  # a plug-in's file, whatever the kind (a sweep may vary it)
            plugin = entry_file(self.policy.entry, self.base_dir) if self.policy.entry else None
        except InputError:  # malformed: refused where it is used (kind = "python")
            plugin = None
        if plugin is not None:
            name = self.policy.entry.rpartition(":")[2]
            data["policy"]["entry"] = f"{portable_path(plugin, Path(out_dir))}:{name}"
        return tomli_w.dumps(data)

    def policy_file(self) -> Path | None:
        """The plug-in's file (``policy.entry = "file.py:Name"``, against :attr:`base_dir`)
        when ``policy.kind = "python"``; ``None`` otherwise or for a module entry."""
        if self.policy.kind != "python":
            return None
        return entry_file(self.policy.entry, self.base_dir)


def _drop_none(value: Any) -> Any:
    """TOML has no null: a ``None`` field is left out, so it takes its default again."""
    if isinstance(value, dict):
        return {k: _drop_none(v) for k, v in value.items() if v is not None}
    if isinstance(value, list | tuple):
        return [_drop_none(v) for v in value]
    return value


def _convert(value: Any, hint: Any, where: str) -> Any:
    """Check and convert one TOML value against a type hint; raise naming ``where``."""
    origin = get_origin(hint)
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        if not isinstance(value, dict):
            raise InputError(f"{where}: expected a table, got {type(value).__name__}")
        return _build(hint, value, where)
    if origin is Literal:
        if value not in get_args(hint):
            choices = ", ".join(repr(a) for a in get_args(hint))
            raise InputError(f"{where}: {value!r} is not one of {choices}")
        return value
    if origin is tuple:
        args = get_args(hint)
        if not isinstance(value, list):
            raise InputError(f"{where}: expected an array, got {type(value).__name__}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(v, args[0], f"{where}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise InputError(f"{where}: expected {len(args)} values, got {len(value)}")
        pairs = enumerate(zip(value, args, strict=True))
        return tuple(_convert(v, a, f"{where}[{i}]") for i, (v, a) in pairs)
    if origin is not None and type(None) in get_args(hint):  # Optional[X]
        inner = next(a for a in get_args(hint) if a is not type(None))
        return _convert(value, inner, where)
    if origin in (Union, UnionType):  # X | Y: the first that takes the value
        for arm in get_args(hint):
            try:
                return _convert(value, arm, where)
            except InputError:
                continue
        choices = " or ".join(_describe(arm) for arm in get_args(hint))
        raise InputError(f"{where}: expected {choices}, got {value!r}")
    if origin is dict:  # a free table, passed on as it is (a plug-in's params)
        if not isinstance(value, dict):
            raise InputError(f"{where}: expected a table, got {type(value).__name__}")
        return dict(value)
    if hint is bool:
        if not isinstance(value, bool):
            raise InputError(f"{where}: expected true or false, got {value!r}")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise InputError(f"{where}: expected an integer, got {value!r}")
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise InputError(f"{where}: expected a number, got {value!r}")
        if not math.isfinite(value):
            raise InputError(f"{where}: must be a finite number, got {value!r}")
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise InputError(f"{where}: expected a string, got {value!r}")
        return value
    raise TypeError(f"unsupported scenario field type {hint!r} at {where}")  # a bug, not input


def _describe(hint: Any) -> str:
    """What a value of ``hint`` is, for a message: ``a number``, ``'rigid'``."""
    if get_origin(hint) is Literal:
        return " or ".join(repr(a) for a in get_args(hint))
    return {float: "a number", int: "an integer", bool: "true or false", str: "a string"}.get(
        hint, str(hint)
    )


def _build(cls: type, table: dict[str, Any], where: str):
    hints = get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls) if f.name not in ("base_dir", "source")]
    unknown = sorted(set(table) - set(names))
    if unknown:
        prefix = f"{where}: " if where else ""
        raise InputError(f"{prefix}unknown key {unknown[0]!r}; valid keys are {', '.join(names)}")
    required = [
        f.name
        for f in dataclasses.fields(cls)
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
    ]
    missing = [name for name in required if name not in table]
    if missing:
        prefix = f"{where}: " if where else ""
        raise InputError(f"{prefix}missing required key {missing[0]!r}")
    values = {}
    for name in names:
        if name in table:
            values[name] = _convert(table[name], hints[name], f"{where}.{name}" if where else name)
    try:  # the class checks its own fields, naming them: here they are keys of ``where``
        return cls(**values)
    except InputError as exc:
        message = str(exc)  # (HandImpedance names its keys human.<key> itself)
        named = not where or message.startswith(f"{where}.")
        raise InputError(message if named else f"{where}.{message}") from None


DT_MIN = math.sqrt(_validate.DBL_MIN)
"""Least ``plant.dt``, 1.5e-154 s: a tick's position update adds ``dt^2 / 2`` times the
acceleration, and below this ``dt^2`` is subnormal (and, under 2.2e-162, 0: nothing would
move). (Far larger ticks already make a run of a second pass the default bound on ticks,
:data:`wam_mic.experiments.runner.MAX_TICKS`.)"""

NAME_MAX_BYTES = 255 - len(".") - len(".partial-") - 7
"""Longest scenario ``name``, 238 bytes (UTF-8): a file name is at most 255 bytes on Linux
(``NAME_MAX``), and the run's output folder ``runs/<name>`` has hidden siblings
``.<name>.partial-<pid>`` (:mod:`wam_mic.storage.folders`), a pid at most 7 digits (Linux's
``pid_max`` is at most 2**22)."""


def check_name(name: str, where: str = "name") -> str:
    """Return ``name`` if it is a plain file name: not empty, not ``.`` or ``..``, no path
    separator (``/`` or ``\\``), no NUL, at most :data:`NAME_MAX_BYTES` bytes. It becomes
    the default output folder ``runs/<name>``, which a run replaces whole; anything else
    would make that folder ``runs/`` itself, a parent, or a path elsewhere.

    Raises:
        InputError: naming ``where``.
    """
    if name in ("", ".", ".."):
        raise InputError(f"{where}: {name!r} is not a file name (it names a folder itself)")
    bad = next((c for c in ("/", "\\", "\0") if c in name), None)
    if bad is not None:
        raise InputError(
            f"{where}: {name!r} holds {bad!r}; it must be a plain file name, as it becomes "
            "the output folder runs/<name>"
        )
    size = len(name.encode("utf-8", "surrogateescape"))
    if size > NAME_MAX_BYTES:
        raise InputError(f"{where}: {size} bytes, more than the {NAME_MAX_BYTES} a name may take")
    return name


def lambda_R_min_for_tick(lambda_E: float, signal_variance: float, dt: float) -> float:
    """The least ``lambda_R`` [s^2] for which any gain of the GP policy is stable on a
    unit-mass plant ticking at ``dt`` [s].

    Under gains ``k_P``, ``k_V`` held over a tick, a unit mass steps, per axis of the error,
    ``x' = x + dt v + dt^2/2 a``, ``v' = v + dt a``, ``a = -k_P x - k_V v``
    (:func:`wam_mic.sim.pointmass.simulate_pointmass`). Its characteristic polynomial is
    ``z^2 - (2 - k_P dt^2/2 - k_V dt) z + (1 - k_V dt + k_P dt^2/2)``, and Jury's test
    ``1 + trace + det = 4 - 2 k_V dt > 0`` fails from ``k_V = 2 / dt`` on: a mode then grows
    at every tick. (MuJoCo's semi-implicit Euler, the WAM's, needs ``2 k_V dt + k_P dt^2
    < 4``, stricter.) The GP policy's gains are ``k_P = sqrt(q E / lambda_R)``, ``k_V =
    sqrt(k_P^2 + 2 k_P)`` with ``q = 1 / variance >= 1 / signal_variance`` and ``E >=
    lambda_E``, so each is at least that of ``k = sqrt(lambda_E / (signal_variance
    lambda_R))``, its far-field gain, which every run also falls back to when the tracker
    is lost. ``sqrt(k^2 + 2 k) < 2 / dt`` iff ``k < sqrt(1 + 4 / dt^2) - 1``, i.e. iff
    ``lambda_R`` exceeds the value returned; below it, no gain the policy can command is
    stable on the tick.
    """
    k_max = math.hypot(1.0, 2.0 / dt) - 1.0  # sqrt(1 + 4 / dt^2) - 1, without overflow
    return lambda_E / signal_variance / k_max / k_max


def _first_tick(start: float, dt: float) -> int | None:
    """The least tick ``k >= 0`` whose time ``k * dt`` (the float product, as the run's
    ``np.arange(N) * dt``) is at least ``start`` [s]; ``None`` past 2**53 ticks, which no
    run reaches."""
    n = start / dt
    if not n < 2.0**53:
        return None
    k = max(0, math.ceil(n) - 1)
    while k * dt < start:
        k += 1
    return k


def check_timing(scenario: Scenario, duration: float | None) -> None:
    """Raise :class:`InputError` unless every perturbation and tracker fault of
    ``scenario`` acts on the plant in a run of ``duration`` [s] (``None``: a duration not
    known yet, only what holds for any run is checked).

    A run of duration ``T`` has the ticks ``t_k = k dt``, ``k = 0 .. n`` with ``n =
    round(T / dt)``; the plant responds to what happens at ticks ``0 .. n - 1`` (the last
    tick's force and command are logged, but no later state follows them). So:

    - a pulse (``perturbations[i]``, active on ``[start, start + duration)``) must cover a
      tick (one shorter than ``dt`` between two ticks covers none), start before ``t_n``,
      and end by ``t_n`` (``start + duration <= t_n``, to 1e-6 of a tick for decimal
      rounding): a pulse cut by the run's end would report the response to a push shorter
      than asked;
    - a tracker window (``sensor.dropouts[i]``, ``sensor.freezes[i]``) must cover a tick
      before ``t_n``; it may run past the end (the tracker stays lost or frozen until then);
    - an outlier (``sensor.outliers[i]``, added at the tick nearest its time) must land on
      a tick before ``t_n``;
    - the tracker's ``sensor.latency`` must be shorter than the run, or it delivers nothing.

    It costs a few float operations per event: cheap enough for every variant of a sweep
    (with ``duration`` from :func:`run_duration` when the scenario does not fix it).
    """
    dt = scenario.plant.dt
    source = scenario.source or scenario.name

    def fail(message: str):
        raise InputError(f"{source}: {message}")

    if duration is not None and not duration / dt < 2.0**53:
        duration = None  # no run this long can be simulated; its tick count is refused
    last = None if duration is None else round(duration / dt)
    end = math.inf if last is None else last * dt  # the last tick's time
    windows = [
        (f"perturbations[{i}]", p.start, p.duration) for i, p in enumerate(scenario.perturbations)
    ]
    for kind in ("dropouts", "freezes"):
        windows += [
            (f"sensor.{kind}[{i}]", w.start, w.duration)
            for i, w in enumerate(getattr(scenario.sensor, kind))
        ]
    for key, start, length in windows:
        first = _first_tick(start, dt)
        if first is not None and not first * dt < start + length:
            fail(
                f"{key}: [{start:g}, {start + length:g}) s holds no tick of plant.dt = "
                f"{dt:g} s, so it acts on nothing"
            )
        if last is None:
            continue
        if start > end:
            fail(f"{key}.start: {start:g} s is after the run ends ({end:g} s)")
        if first is None or first >= last:
            fail(
                f"{key}.start: {start:g} s: its first tick is not before the run's end "
                f"({end:g} s), so it acts on nothing the plant responds to"
            )
        if key.startswith("perturbations") and start + length > end + 1e-6 * dt:
            fail(
                f"{key}: {start:g} s + {length:g} s ends at {start + length:g} s, after the "
                f"run's end ({end:g} s), which would cut it; end it by {end:g} s"
            )
    if last is None:
        return
    if scenario.sensor.latency >= end:
        fail(
            f"sensor.latency: {scenario.sensor.latency:g} s is not shorter than the run "
            f"({end:g} s): the tracker would deliver no sample of it"
        )
    for i, outlier in enumerate(scenario.sensor.outliers):
        t = outlier.time
        if t > end:
            fail(f"sensor.outliers[{i}].time: {t:g} s is after the run ends ({end:g} s)")
        k = min(math.floor(t / dt), last)
        if k + 1 <= last and abs((k + 1) * dt - t) < abs(k * dt - t):
            k += 1
        if k >= last:
            fail(
                f"sensor.outliers[{i}].time: {t:g} s lands on the run's last tick "
                f"({end:g} s), which no state follows"
            )


def known_duration(scenario: Scenario) -> float | None:
    """The run's duration [s] if the scenario alone fixes it: its ``duration``, or for
    ``hand.kind = "hold"`` ``hold_duration`` times the number of probe points; ``None``
    when it is the played-back demonstration's (:func:`run_duration`)."""
    if scenario.duration is not None:
        return scenario.duration
    if scenario.hand.kind == "hold":
        return scenario.hand.hold_duration * len(scenario.uncertainty.distances)
    return None


def run_duration(scenario: Scenario) -> float:
    """The run's duration [s]: :func:`known_duration`, or else that of the played-back
    demonstration, read from its file's ``time`` alone
    (:func:`~wam_mic.demos.format.demonstration_duration`).

    Raises:
        InputError: that file is missing or invalid.
    """
    duration = known_duration(scenario)
    if duration is not None:
        return duration
    path = scenario.demonstration_paths()[scenario.demonstrations.playback]
    return demonstration_duration(path)


def _check(scenario: Scenario, source: str) -> None:
    """Value checks that types alone do not express."""

    def fail(message: str):
        raise InputError(f"{source}: {message}")

    try:
        check_name(scenario.name)
        _validate.seed(scenario.seed, "seed")
    except InputError as exc:
        fail(str(exc))
    plant = scenario.plant
    if not DT_MIN <= plant.dt <= 0.01:
        fail(f"plant.dt: must be in [{DT_MIN:.3g}, 0.01] s, got {plant.dt}")
    try:
        impedance = scenario.human.impedance()
        if impedance is not None:
            impedance.check_step(plant.dt)
    except InputError as exc:
        fail(str(exc))
    policy = scenario.policy  # each field in its range (PolicyConfig): the tick's bound divides
    if plant.unit_mass:
        least = lambda_R_min_for_tick(policy.lambda_E, policy.signal_variance, plant.dt)
        if policy.lambda_R <= least:
            fail(
                f"policy.lambda_R: {policy.lambda_R:g} is not above {least:.3g} s^2, under "
                "which no gain the policy can command is stable on the plant's tick (its "
                f"softest damping passes 2 / plant.dt = {2 / plant.dt:g} 1/s; lambda_E = "
                f"{policy.lambda_E:g}, signal_variance = {policy.signal_variance:g}; see "
                "wam_mic.experiments.scenario.lambda_R_min_for_tick)"
            )
    try:  # the parameter classes' joint bounds (float64), each naming its field
        policy.gp_parameters()
        policy.gmr_parameters()
    except InputError as exc:
        fail(f"policy.{exc}")
    every = 1.0 / (policy.rate * plant.dt) if policy.rate > 0 else 0
    if not (every >= 1.0 - 1e-9 and abs(every - round(every)) < 1e-6):
        default = " (the default)" if policy.rate == PolicyConfig.rate else ""
        fail(
            f"policy.rate: {policy.rate:g} Hz{default} must divide the loop's "
            f"{1.0 / plant.dt:g} Hz (1 / plant.dt); set policy.rate to "
            f"{1.0 / plant.dt:g} to query the policy every tick"
        )
    if every > _validate.SEED_MAX:  # a tick count, held in a NumPy int64
        fail(
            f"policy.rate: {policy.rate:g} Hz queries every {every:.3g} ticks, past the "
            "2**63 - 1 a tick counter holds"
        )
    if policy.n_components < 1:
        fail(f"policy.n_components: must be >= 1, got {policy.n_components}")
    _check_baseline_and_plugin(scenario, fail)
    demos = scenario.demonstrations
    if not demos.files:
        fail("demonstrations.files: needs at least one file")
    if not 1 <= demos.gp_uses <= len(demos.files):
        fail(f"demonstrations.gp_uses: must be in 1..{len(demos.files)}, got {demos.gp_uses}")
    if not 0 <= demos.playback < len(demos.files):
        fail(f"demonstrations.playback: must be in 0..{len(demos.files) - 1}, got {demos.playback}")
    if scenario.duration is not None and not scenario.duration >= plant.dt:
        fail(
            f"duration: must be at least plant.dt = {plant.dt:g} s (one step), "
            f"got {scenario.duration}"
        )
    if not scenario.hand.hold_duration >= plant.dt:
        fail(
            f"hand.hold_duration: must be at least plant.dt = {plant.dt:g} s (one tick at "
            f"each point), got {scenario.hand.hold_duration}"
        )
    if not 0 <= scenario.hand.ramp < scenario.hand.hold_duration:
        fail(f"hand.ramp: must be in [0, hold_duration) s, got {scenario.hand.ramp}")
    probe = scenario.uncertainty
    if not any(probe.direction):
        fail("uncertainty.direction: must not be the zero vector")
    squared = math.fsum(d * d for d in probe.direction)
    if not _validate.DBL_MIN <= squared <= _validate.DBL_MAX:
        fail(
            f"uncertainty.direction: {list(probe.direction)} has a squared length "
            f"{squared:.3g} outside [{_validate.DBL_MIN:.3g}, {_validate.DBL_MAX:.3g}], "
            "where normalising it is exact to round-off; scale it"
        )
    if not probe.distances:
        fail("uncertainty.distances: needs at least one distance (the probe points p1, ...)")
    if any(d < 0 for d in probe.distances):
        fail("uncertainty.distances: must be >= 0 m")
    duration = known_duration(scenario)
    if duration is not None and not duration / plant.dt < 2.0**53:
        fail(
            f"duration: {duration:g} s is {duration / plant.dt:.3g} ticks of plant.dt, past "
            "2**53, where tick counts stop being exact doubles"
        )
    check_timing(scenario, duration)


def _check_baseline_and_plugin(scenario: Scenario, fail) -> None:
    """The keys of the constant and variance-threshold baselines and of a plug-in: their
    values (whatever the kind, so that a sweep over ``policy.kind`` is checked whole), and
    for ``kind = "python"`` an entry that names a file that exists (its import waits for the
    run: loading a scenario runs no plug-in code)."""
    policy = scenario.policy
    for key in ("stiffness", "damping"):
        value = getattr(policy, key)
        if isinstance(value, tuple) and not all(
            v > 0 if key == "stiffness" else v >= 0 for v in value
        ):
            fail(
                f"policy.{key}: must be {'> 0' if key == 'stiffness' else '>= 0'}, "
                f"got {list(value)}"
            )
    if not 0.0 <= policy.variance_threshold < 1.0:
        fail(f"policy.variance_threshold: must be in [0, 1), got {policy.variance_threshold}")
    if policy.kind != "python":
        return
    if not policy.entry:
        fail(
            "policy.entry: kind = 'python' needs an entry, 'file.py:Name' or 'package.module:Name'"
        )
    try:
        path = scenario.policy_file()
    except InputError as exc:
        fail(f"policy.{exc}")
    if path is not None and not path.is_file():
        fail(f"policy.entry: {policy.entry!r}: no such file {path}")


def scenario_from_dict(
    table: dict[str, Any], *, name: str, base_dir: Path, source: str
) -> Scenario:
    """Build a :class:`Scenario` from parsed TOML; errors name ``source`` and the key."""
    table = {"name": name, **table}
    try:
        scenario = _build(Scenario, table, "")
    except InputError as exc:
        raise InputError(f"{source}: {exc}") from None
    scenario = dataclasses.replace(scenario, base_dir=base_dir, source=source)
    _check(scenario, source)
    return scenario


def read_toml(path: Path) -> dict[str, Any]:
    """The parsed TOML file ``path`` (a scenario's or a sweep's).

    Raises:
        InputError: it cannot be read or is not TOML; the message names the file.
    """
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: not valid TOML ({exc})") from None
    except OSError as exc:
        raise InputError(f"{path}: not readable ({exc.strerror})") from None


def find_scenario(name: str) -> Path | None:
    """The file of the scenario called ``name`` in :func:`wam_mic.assets.scenario_dirs`
    (``$WAM_MIC_SCENARIOS``'s folders first, then the bundled one), or ``None``."""
    for folder in scenario_dirs():
        path = folder / f"{name}.toml"
        if path.is_file():
            return path
    return None


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Read a scenario by name (``"transport"``, looked up in ``$WAM_MIC_SCENARIOS`` then
    among the bundled ones) or from a TOML file path. A name without ``.toml`` is a path
    only when such a file exists: a folder of that name (``runs/transport``, a run's output)
    does not hide the scenario.

    Raises:
        InputError: no such scenario, unreadable TOML, an unknown key, or a bad value; the
            message names the file and the key.
    """
    path = Path(name_or_path)
    if path.suffix != ".toml" and not path.is_file():
        found = find_scenario(str(name_or_path))
        if found is None:
            where = f" or in ${SCENARIOS_ENV}" if os.environ.get(SCENARIOS_ENV) else ""
            raise InputError(
                f"{name_or_path}: no such scenario{where}; bundled ones are "
                f"{', '.join(bundled_scenarios()) or 'none'}"
            )
        path = found
    if not path.is_file():
        raise InputError(f"{path}: no such scenario file")
    table = read_toml(path)
    return scenario_from_dict(
        table, name=path.stem, base_dir=path.resolve().parent, source=str(path)
    )


def scenarios_in(folder: str | os.PathLike) -> dict[str, str]:
    """The scenarios in ``folder``: name -> one-line description (or why it is invalid)."""
    out = {}
    for path in sorted(Path(folder).glob("*.toml")):
        try:
            out[path.stem] = load_scenario(path).description
        except InputError as exc:
            out[path.stem] = f"(invalid: {exc})"
    return out


def bundled_scenarios() -> dict[str, str]:
    """The bundled scenarios: name -> one-line description (empty if none is installed)."""
    try:
        return scenarios_in(bundled_dir("scenarios"))
    except FileNotFoundError:
        return {}
