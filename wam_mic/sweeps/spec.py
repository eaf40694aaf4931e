"""Sweep files: TOML read into frozen dataclasses, expanded into validated variants.

A sweep names a base scenario and the axes along which it varies::

    base = "perturbation"              # a scenario name, or a TOML path relative to this file
    mode = "grid"                      # "grid": every combination; "zip": axes taken together
    repeats = 1                        # seeds per combination: seed, seed + 1, ...
    metrics = ["tracking.rms_position_m.*"]   # optional: the figures' metrics (glob patterns)

    [[axis]]
    key = "perturbations.1.force"      # a dotted path into the scenario; list items by index
    values = [[-10.0, 0, 0], [-50.0, 0, 0]]

    [[axis]]
    key = "policy.lambda_R"
    logspace = [0.01, 1.0, 5]          # 5 values from 0.01 to 1.0, evenly spaced in log

An axis takes exactly one of ``values`` (any TOML values), ``linspace = [a, b, n]`` (``n``
values from ``a`` to ``b``; integers when ``a``, ``b`` and every step are) or
``logspace = [a, b, n]`` (``n`` values from ``a`` to ``b``, both > 0, evenly spaced in log:
:func:`numpy.geomspace`, not the exponents of :func:`numpy.logspace`). ``key`` may be a list
of keys that all take the axis's value (both pulses of a run pushed alike). ``name`` labels
the axis in the results table and figures (default: the key, or the keys joined by ``+``);
it may not be one of the table's own columns (:data:`FIXED_COLUMNS`), except ``seed`` for
an axis on the seed alone without repeats, whose values are that column's.
``along = [[dx, dy, dz], ...]`` makes a vector axis from scalar magnitudes: each magnitude
times each direction (normalised), directions outermost; the table then also has the
columns ``NAME.magnitude`` and ``NAME.direction``.

An axis may set several keys at once, to other values each: ``set`` instead of ``key`` and
its values, an array of tables whose leaves are dotted keys and their values (merged into
the scenario, an array replacing the base's), with ``labels``, one per table, for the
table's column and the figures (default: the settings as ``key=value, ...``)::

    [[axis]]
    name = "policy"
    labels = ["gp", "gp + tank", "stiff"]
    set = [
      { policy.kind = "gp" },
      { policy.kind = "gp", safety.energy_tank = true },
      { policy.kind = "constant", policy.stiffness = "stiff" },
    ]

Two keys are the sweep's, not the scenario's (:data:`SWEEP_KEYS`), and either kind of axis
may set them:

- ``base``: the variant's base scenario, a name or a path as the file's ``base`` (which an
  axis that sets ``base`` on every value makes optional); the run is named after it;
- ``demonstrations.first``: the index ``i`` of one of the base's ``demonstrations.files``,
  moved to the front (the others after it in their order) with ``demonstrations.playback
  = 0``, after every other key is set: the GP learns from the first
  ``demonstrations.gp_uses`` files, so with ``gp_uses = 1`` demonstration ``i`` is the
  GP's and the hand played back, and the GMM/GMR baseline still learns from all of them.

Every variant is the base scenario's parsed TOML table with the axis values set, read by the
scenario loader (:func:`wam_mic.experiments.scenario.scenario_from_dict`): all of them are
validated before the first run starts, and a bad key or value names the axis and the
variant. The ``r``-th repeat of a combination runs with seed ``seed + r``, ``seed`` that of
the variant's scenario.

A sweep's size (:attr:`Sweep.size`: the product of the axes' lengths for a grid, their
common length for a zip, times ``repeats``; an ``along`` axis is as long as its magnitudes
times its directions) is known from the file alone: ``linspace`` and ``logspace`` values are
computed when read (:class:`Spaced`), never listed. :func:`resolve` refuses a sweep of more
than :data:`MAX_VARIANTS` variants (``wam-mic sweep --allow-large`` lifts the bound) before
it expands anything.
"""

from __future__ import annotations

import copy
import dataclasses
import fnmatch
import hashlib
import json
import math
import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, NoReturn

import numpy as np

from wam_mic._validate import SEED_MAX
from wam_mic.assets import bundled_dir, scenario_dirs
from wam_mic.errors import InputError
from wam_mic.experiments.scenario import (
    Scenario,
    check_timing,
    find_scenario,
    known_duration,
    read_toml,
    run_duration,
    scenario_from_dict,
)

SWEEPS_FOLDER = "sweeps"
"""Sub-folder of a scenario folder (the bundled one, ``$WAM_MIC_SCENARIOS``'s) holding sweeps."""

KEY_METRICS = (
    "tracking.rms_position_m.*",
    "perturbations.*.max_deviation_m.*",
    "perturbations.*.recovery_s*",
    "gains.max_stiffness.*",
    "torques.saturated_fraction",
    "limits.min_joint_margin_rad*",
)
"""Glob patterns of the results-table columns drawn in the figures when the sweep file names
no ``metrics``."""

MAX_VARIANTS = 100_000
"""The most variants :func:`resolve` expands unless told otherwise (``max_variants=None``,
``wam-mic sweep --allow-large``): every variant is held in memory, validated and listed
before the first run starts."""

MAX_SPACED = 2**53
"""The most values of a ``linspace`` or ``logspace`` axis: every index is exact as a float."""

Fail = Callable[[str], NoReturn]
"""Raises an :class:`InputError` naming the sweep file."""

_SWEEP_KEYS = ("description", "base", "mode", "repeats", "metrics", "study", "axis")
_AXIS_KEYS = ("key", "name", "values", "linspace", "logspace", "along", "set", "labels")

FIXED_COLUMNS = ("variant", "hash", "repeat", "seed", "status", "error", "elapsed_s")
"""The columns every sweep table starts with (:mod:`wam_mic.sweeps.table`); no axis takes
their names, which would overwrite them."""

BASE_KEY = "base"
"""The key that selects a variant's base scenario (a name, or a path relative to the sweep)."""

FIRST_KEY = "demonstrations.first"
"""The key that moves one demonstration to the front of ``demonstrations.files`` and plays it
back (see the module)."""

SWEEP_KEYS = (BASE_KEY, FIRST_KEY)
"""Keys an axis may set that the sweep applies itself, not the scenario loader."""

STUDIES = ("frontier",)
"""Studies a sweep file may name (``study``): written from its table after the sweep
(:mod:`wam_mic.sweeps.frontier`)."""

STUDY_AXES: dict[str, tuple[str, ...]] = {"frontier": ("policy", "demonstration")}
"""The axes (by name) each study reads."""


@dataclass(frozen=True)
class Axis:
    """One axis of a sweep: the scenario keys it sets and the values it takes."""

    name: str
    """Label in the results table and the figures."""
    keys: tuple[str, ...]
    """Dotted paths into the scenario table that all take the axis's value."""
    values: Sequence[Any]
    """The values, as TOML data (numbers, strings, booleans, arrays, tables): a tuple as
    listed, or a :class:`Spaced` or :class:`Along` sequence that computes each when read."""
    spacing: Literal["values", "linear", "log"] = "values"
    """How the values were given: listed, ``linspace`` or ``logspace`` (a log-scaled plot)."""
    magnitudes: Sequence[float] | None = None
    """``along`` axes: the magnitude of each value (same length as :attr:`values`)."""
    directions: Sequence[tuple[float, ...]] | None = None
    """``along`` axes: the direction of each value, as given in the file."""
    settings: tuple[tuple[tuple[str, Any], ...], ...] | None = None
    """``set`` axes: per value, the (dotted key, value) pairs it sets; :attr:`values` are
    then the labels and :attr:`keys` every key any of them sets."""

    def assignments(self, i: int) -> list[tuple[str, Any]]:
        """The (dotted key, value) pairs that value ``i`` sets."""
        if self.settings is not None:
            return list(self.settings[i])
        value = self.values[i]
        return [(key, value) for key in self.keys]

    @property
    def size(self) -> int:
        """The number of values (not bounded by ``sys.maxsize``, unlike ``len``)."""
        values = self.values
        return values.size if isinstance(values, _Computed) else len(values)

    @property
    def numeric(self) -> bool:
        """Whether the values are plain numbers (a figure's horizontal axis)."""
        if isinstance(self.values, _Computed):
            return self.values.numeric
        return all(_is_number(v) for v in self.values)

    def columns(self, i: int) -> dict[str, Any]:
        """The results-table columns of value ``i``: ``NAME`` (a scalar, or an array or
        table as a JSON string), ``NAME.0``, ``NAME.1``, ... for an array of numbers, and
        ``NAME.magnitude``, ``NAME.direction`` (JSON) for an ``along`` axis."""
        value = self.values[i]
        if isinstance(value, bool | int | float | str):
            out = {self.name: value}
        else:
            out = {self.name: json.dumps(value)}
            if isinstance(value, list) and all(_is_number(v) for v in value):
                out.update({f"{self.name}.{k}": v for k, v in enumerate(value)})
        if self.magnitudes is not None and self.directions is not None:
            out[f"{self.name}.magnitude"] = self.magnitudes[i]
            out[f"{self.name}.direction"] = json.dumps(list(self.directions[i]))
        return out


@dataclass(frozen=True)
class Sweep:
    """A sweep file, read and checked (its variants come from :func:`resolve`)."""

    name: str
    """The sweep file's stem."""
    path: Path
    """The sweep file."""
    base: Path
    """The base scenario's file: the file's ``base``, or the first an axis sets."""
    axes: tuple[Axis, ...]
    mode: Literal["grid", "zip"] = "grid"
    repeats: int = 1
    """Runs per combination of axis values, seeds ``seed``, ``seed + 1``, ..."""
    metrics: tuple[str, ...] = KEY_METRICS
    """Glob patterns of the results-table columns the figures draw."""
    description: str = ""
    bases: tuple[tuple[str, Path], ...] = ()
    """The base scenarios an axis sets (``base``): each as written, and its file."""
    study: str | None = None
    """The study written from the table after the sweep (one of :data:`STUDIES`), or none."""

    def base_of(self, text: str | None) -> Path:
        """The file of the base scenario ``text`` (as an axis sets it; ``None``: the file's)."""
        return self.base if text is None else dict(self.bases)[text]

    @property
    def combination_count(self) -> int:
        """The number of combinations of axis values: the product of the axes' sizes for a
        grid, their common size for a zip (1 without an axis)."""
        sizes = [axis.size for axis in self.axes]
        if self.mode == "zip":
            return sizes[0] if sizes else 1
        return math.prod(sizes)

    @property
    def size(self) -> int:
        """The number of variants: :attr:`combination_count` times :attr:`repeats`."""
        return self.combination_count * self.repeats

    def shape(self) -> str:
        """``grid of NAME (n) x NAME (n), R repeat(s)``: how :attr:`size` comes about."""
        axes = " x ".join(f"{a.name} ({a.size:,})" for a in self.axes) or "no axis"
        return f"{self.mode} of {axes}, {self.repeats} repeat(s)"

    def combinations(self) -> Iterator[tuple[int, ...]]:
        """For each combination, the index of its value on each axis, in run order (grid:
        the first axis slowest); produced one at a time."""
        sizes = [axis.size for axis in self.axes]
        if self.mode == "zip":
            return ((i,) * len(sizes) for i in range(sizes[0] if sizes else 1))
        # Not itertools.product, which first stores every value of each range it is given.
        return (_digits(k, sizes) for k in range(math.prod(sizes)))

    def metric_columns(self, columns) -> list[str]:
        """The columns among ``columns`` that :attr:`metrics` selects, in pattern order."""
        out: list[str] = []
        for pattern in self.metrics:
            out += [c for c in columns if fnmatch.fnmatchcase(c, pattern) and c not in out]
        return out


@dataclass(frozen=True)
class Variant:
    """One run of a sweep: the base scenario with one value per axis, and a seed."""

    index: int
    """Position in the sweep, from 0 (combination-major, repeats innermost)."""
    choice: tuple[int, ...]
    """Index of the value taken on each axis."""
    repeat: int
    """Which repeat, from 0."""
    scenario: Scenario
    """The resolved scenario, its ``seed`` the one this variant runs with."""
    toml: str
    """The resolved scenario as written to ``runs/<hash>/scenario.toml``."""
    hash: str
    """Short hex SHA-256 of :attr:`toml` and the seed: the run's folder name. Whether a
    result found there may be reused also depends on the demonstrations' bytes and the
    wam_mic version, which its ``variant.json`` records
    (:func:`wam_mic.sweeps.executor.variant_inputs`)."""

    @property
    def seed(self) -> int:
        """The seed the variant runs with."""
        return self.scenario.seed

    def columns(self, axes: tuple[Axis, ...]) -> dict[str, Any]:
        """The results-table columns of its axis values (see :meth:`Axis.columns`)."""
        out: dict[str, Any] = {}
        for axis, i in zip(axes, self.choice, strict=True):
            out.update(axis.columns(i))
        return out

    def describe(self, axes: tuple[Axis, ...]) -> str:
        """``name=value, ...`` on one line."""
        return f"{_label(axes, self.choice)}, seed={self.seed}"


def _digits(k: int, sizes: list[int]) -> tuple[int, ...]:
    """``k`` in the mixed radix ``sizes``, the first digit the slowest: the ``k``-th
    element of ``itertools.product(*map(range, sizes))``."""
    digits = []
    for n in reversed(sizes):
        k, digit = divmod(k, n)
        digits.append(digit)
    return tuple(reversed(digits))


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _short(value: Any) -> str:
    return value if isinstance(value, str) else json.dumps(value)


def _label(axes: tuple[Axis, ...], choice: tuple[int, ...]) -> str:
    """``name=value, ...`` of one combination."""
    return ", ".join(f"{a.name}={_short(a.values[i])}" for a, i in zip(axes, choice, strict=True))


def find_sweep(name: str) -> Path | None:
    """The file of the sweep called ``name``: ``sweeps/NAME.toml`` in
    ``$WAM_MIC_SCENARIOS``'s folders, then in the bundled scenarios; or ``None``."""
    for folder in scenario_dirs():
        path = folder / SWEEPS_FOLDER / f"{name}.toml"
        if path.is_file():
            return path
    return None


def bundled_sweeps() -> list[Path]:
    """The bundled sweep files (``scenarios/sweeps/*.toml``)."""
    try:
        return sorted((bundled_dir("scenarios") / SWEEPS_FOLDER).glob("*.toml"))
    except FileNotFoundError:
        return []


def load_sweep(name_or_path: str | os.PathLike) -> Sweep:
    """Read and check a sweep file (by path, or a bundled sweep's name).

    Raises:
        InputError: no such file, unreadable TOML, an unknown key, a bad value, or a base
            scenario that cannot be found; one line naming the file and the key.
    """
    path = Path(name_or_path)
    if path.suffix != ".toml" and not path.exists():
        found = find_sweep(str(name_or_path))
        if found is None:
            bundled = ", ".join(p.stem for p in bundled_sweeps()) or "none"
            raise InputError(f"{name_or_path}: no such sweep; bundled ones are {bundled}")
        path = found
    if not path.is_file():
        raise InputError(f"{path}: no such sweep file")
    return sweep_from_dict(read_toml(path), path)


def sweep_from_dict(table: dict[str, Any], path: Path) -> Sweep:
    """Build a :class:`Sweep` from parsed TOML read from ``path`` (errors name it)."""

    def fail(message: str) -> NoReturn:
        raise InputError(f"{path}: {message}")

    unknown = sorted(set(table) - set(_SWEEP_KEYS))
    if unknown:
        fail(f"unknown key {unknown[0]!r}; valid keys are {', '.join(_SWEEP_KEYS)}")
    if "base" in table and not isinstance(table["base"], str):
        fail(f"base: expected a string, got {table['base']!r}")
    description = table.get("description", "")
    if not isinstance(description, str):
        fail(f"description: expected a string, got {description!r}")
    mode = table.get("mode", "grid")
    if mode not in ("grid", "zip"):
        fail(f"mode: {mode!r} is not one of 'grid', 'zip'")
    repeats = table.get("repeats", 1)
    if isinstance(repeats, bool) or not isinstance(repeats, int) or repeats < 1:
        fail(f"repeats: expected an integer >= 1, got {repeats!r}")
    metrics = table.get("metrics", list(KEY_METRICS))
    if not isinstance(metrics, list) or not all(isinstance(m, str) for m in metrics):
        fail(f"metrics: expected an array of strings (column patterns), got {metrics!r}")
    raw_axes = table.get("axis", [])
    if not isinstance(raw_axes, list) or not all(isinstance(a, dict) for a in raw_axes):
        fail("axis: expected an array of tables ([[axis]])")
    axes = tuple(_axis(raw, f"axis {i + 1}", fail) for i, raw in enumerate(raw_axes))
    names = [axis.name for axis in axes]
    for n, axis in enumerate(axes):
        if names.count(axis.name) > 1:
            fail(f"axis name {axis.name!r} is used twice; give one axis a 'name'")
        # An axis on the seed alone, one run per combination, is the seed column itself.
        if axis.name in FIXED_COLUMNS and not (axis.keys == ("seed",) and repeats == 1):
            fail(
                f"axis {n + 1} ({axis.name}): {axis.name!r} is a column of every sweep's table "
                f"({', '.join(FIXED_COLUMNS)}); give the axis another 'name'"
            )
    if mode == "zip" and len({axis.size for axis in axes}) > 1:
        sizes = ", ".join(f"{axis.name}: {axis.size:,}" for axis in axes)
        fail(f"mode = 'zip' takes axes of equal length, got {sizes}")
    study = table.get("study")
    if study is not None and study not in STUDIES:
        fail(f"study: {study!r} is not one of {', '.join(map(repr, STUDIES))}")
    for needed in STUDY_AXES[study] if study is not None else ():
        if needed not in names:
            fail(f"study = {study!r} reads an axis named {needed!r}; the sweep has none")
    bases: dict[str, Path] = {}
    everywhere = False  # an axis sets the base on every value
    for n, axis in enumerate(axes):
        texts = [dict(axis.assignments(i)).get(BASE_KEY) for i in range(_small(axis))]
        for text in texts:
            if text is None:
                continue
            if not isinstance(text, str):
                fail(f"axis {n + 1} ({axis.name}): base: expected a scenario name or path, "
                     f"got {text!r}")  # fmt: skip
            bases.setdefault(text, _base_path(text, path, f"axis {n + 1} ({axis.name}): base"))
        everywhere = everywhere or (bool(texts) and None not in texts)
    if "base" not in table and not everywhere:
        fail("missing required key 'base' (a scenario name or a scenario TOML path)")
    return Sweep(
        name=path.stem,
        path=path,
        base=_base_path(table["base"], path) if "base" in table else next(iter(bases.values())),
        axes=axes,
        mode=mode,
        repeats=repeats,
        metrics=tuple(metrics),
        description=description,
        bases=tuple(bases.items()),
        study=study,
    )


def _small(axis: Axis) -> int:
    """How many of the axis's values to look at for a ``base``: all of a listed or ``set``
    axis; none of a computed one (numbers, never a scenario)."""
    return 0 if isinstance(axis.values, _Computed) else axis.size


def _base_path(base: str, sweep_path: Path, where: str = "base") -> Path:
    """A scenario name (looked up like ``wam-mic run NAME``) or a path relative to the sweep."""
    candidate = (sweep_path.parent / base).resolve()
    if base.endswith(".toml") or "/" in base or candidate.is_file():
        if not candidate.is_file():
            raise InputError(f"{sweep_path}: {where}: no such scenario file {base!r}")
        return candidate
    found = find_scenario(base)
    if found is None:
        raise InputError(f"{sweep_path}: {where}: no such scenario {base!r}")
    return found.resolve()


def _axis(raw: dict[str, Any], where: str, fail: Fail) -> Axis:
    unknown = sorted(set(raw) - set(_AXIS_KEYS))
    if unknown:
        fail(f"{where}: unknown key {unknown[0]!r}; valid keys are {', '.join(_AXIS_KEYS)}")
    if "set" in raw:
        return _set_axis(raw, where, fail)
    if "labels" in raw:
        fail(f"{where}: labels: only with set (an axis of several keys at once)")
    keys = raw.get("key")
    if isinstance(keys, str):
        keys = [keys]
    if not keys or not isinstance(keys, list) or not all(isinstance(k, str) and k for k in keys):
        fail(f"{where}: key: expected a dotted scenario key or an array of them, got {keys!r}")
    for key in keys:
        if any(part == "" for part in key.split(".")):
            fail(f"{where}: key: {key!r} is not a dotted path")
    name = raw.get("name", "+".join(keys))
    if not isinstance(name, str) or not name:
        fail(f"{where}: name: expected a non-empty string, got {name!r}")
    where = f"{where} ({name})"
    given = [k for k in ("values", "linspace", "logspace") if k in raw]
    if len(given) != 1:
        fail(f"{where}: needs exactly one of values, linspace, logspace, got {len(given)}")
    spacing: Literal["values", "linear", "log"]
    values: Sequence[Any]
    if given[0] == "values":
        if not isinstance(raw["values"], list) or not raw["values"]:
            fail(f"{where}: values: expected a non-empty array")
        values = tuple(raw["values"])
        spacing = "values"
    else:
        values = _spaced(raw[given[0]], given[0], f"{where}: {given[0]}", fail)
        spacing = "linear" if given[0] == "linspace" else "log"
    magnitudes = directions = None
    if "along" in raw:
        magnitudes, directions, values = _along(raw["along"], values, f"{where}: along", fail)
    if BASE_KEY in keys and isinstance(values, _Computed):
        fail(f"{where}: base takes scenario names or paths, listed as values, not numbers")
    return Axis(
        name=name,
        keys=tuple(keys),
        values=values,
        spacing=spacing,
        magnitudes=magnitudes,
        directions=directions,
    )


def _set_axis(raw: dict[str, Any], where: str, fail: Fail) -> Axis:
    """An axis of ``set`` tables, each setting several keys (see the module)."""
    given = [k for k in ("key", "values", "linspace", "logspace", "along") if k in raw]
    if given:
        fail(f"{where}: set takes the place of key and values; {given[0]} is not allowed with it")
    tables = raw["set"]
    if not isinstance(tables, list) or not tables or not all(isinstance(t, dict) for t in tables):
        fail(f"{where}: set: expected a non-empty array of tables of keys and values")
    settings = []
    for n, table in enumerate(tables):
        pairs = _leaves(table, "")
        if not pairs:
            fail(f"{where}: set: table {n} sets nothing")
        for key, _ in pairs:
            if any(part == "" for part in key.split(".")):
                fail(f"{where}: set: table {n}: {key!r} is not a dotted path")
        settings.append(tuple(pairs))
    labels = raw.get("labels")
    if labels is None:
        labels = [", ".join(f"{k}={_short(v)}" for k, v in pairs) for pairs in settings]
    if (
        not isinstance(labels, list)
        or len(labels) != len(settings)
        or not all(isinstance(label, str) and label for label in labels)
    ):
        fail(f"{where}: labels: expected {len(settings)} non-empty strings, one per set table")
    if len(set(labels)) != len(labels):
        fail(f"{where}: labels: {labels!r} are not distinct")
    keys = tuple(dict.fromkeys(key for pairs in settings for key, _ in pairs))
    name = raw.get("name", "+".join(keys))
    if not isinstance(name, str) or not name:
        fail(f"{where}: name: expected a non-empty string, got {name!r}")
    return Axis(name=name, keys=keys, values=tuple(labels), settings=tuple(settings))


def _leaves(table: dict[str, Any], prefix: str) -> list[tuple[str, Any]]:
    """A TOML table's leaves as (dotted key, value): tables walked into, anything else (an
    array of tables too) a value."""
    out: list[tuple[str, Any]] = []
    for key, value in table.items():
        path = f"{prefix}.{key}" if prefix else str(key)
        out += _leaves(value, path) if isinstance(value, dict) and value else [(path, value)]
    return out


def _spaced(spec: Any, kind: str, where: str, fail: Fail) -> Spaced:
    if (
        not isinstance(spec, list)
        or len(spec) != 3
        or not all(_is_number(v) for v in spec)
        or not isinstance(spec[2], int)
    ):
        fail(f"{where}: expected [a, b, n] with numbers a, b and an integer n, got {spec!r}")
    a, b, n = spec
    if n < 1 or not (math.isfinite(a) and math.isfinite(b)):
        fail(f"{where}: needs finite a, b and n >= 1, got {spec!r}")
    if n > MAX_SPACED:
        fail(f"{where}: n = {n:,} is more than {MAX_SPACED:,} values")
    if kind == "logspace" and (a <= 0 or b <= 0):
        fail(f"{where}: a and b are the end values and must be > 0, got {spec!r}")
    return Spaced("log" if kind == "logspace" else "linear", a, b, n)


def _round(value: float) -> float:
    """12 significant digits: 0.05, not geomspace's 0.049999999999999996."""
    return float(f"{value:.12g}")


class _Computed(Sequence):
    """A read-only sequence of :attr:`size` values, each computed when read; equal to any
    sequence of the same values (a tuple included)."""

    numeric = True
    """Whether every value is a plain number."""

    @property
    def size(self) -> int:
        """The number of values (``len`` is this, where it fits in ``sys.maxsize``)."""
        raise NotImplementedError

    def value(self, i: int) -> Any:
        """Value ``i``, ``0 <= i < size``."""
        raise NotImplementedError

    def __len__(self) -> int:
        return self.size

    def __getitem__(self, index):
        if isinstance(index, slice):
            return tuple(self.value(i) for i in range(self.size)[index])
        if not isinstance(index, int):
            raise TypeError(f"indices must be integers or slices, not {type(index).__name__}")
        i = index + self.size if index < 0 else index
        if not 0 <= i < self.size:
            raise IndexError(f"index {index} out of range for {self.size} values")
        return self.value(i)

    def __iter__(self) -> Iterator[Any]:
        return (self.value(i) for i in range(self.size))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Sequence) or isinstance(other, str):
            return NotImplemented
        if len(other) != self.size:
            return False
        return all(a == b for a, b in zip(self, other, strict=True))

    def __hash__(self) -> int:
        return hash((type(self), self.size, self[0], self[-1]))


class Spaced(_Computed):
    """``n`` values from ``a`` to ``b``, each computed when read, as
    :func:`numpy.linspace` (``kind = "linear"``) or :func:`numpy.geomspace` (``"log"``)
    would compute it, both ends exact, rounded to 12 significant digits
    (:func:`_round`); integers for a linear spacing whose ends and step are integers."""

    def __init__(self, kind: Literal["linear", "log"], a: float, b: float, n: int) -> None:
        self.kind, self.a, self.b, self.n = kind, a, b, n
        self.integers = (
            kind == "linear" and isinstance(a, int) and isinstance(b, int)
            and (n == 1 or (b - a) % (n - 1) == 0)
        )  # fmt: skip
        ends = (math.log10(a), math.log10(b)) if kind == "log" else (float(a), float(b))
        self._start, self._stop = ends
        self._delta = self._stop - self._start
        self._step = self._delta / (n - 1) if n > 1 else math.nan

    @property
    def size(self) -> int:
        return self.n

    def _linear(self, i: int) -> float:
        """Element ``i`` of ``numpy.linspace(start, stop, n)``, by numpy's own arithmetic."""
        if self.n > 1 and i == self.n - 1:
            return self._stop
        if self.n == 1:
            return 0.0 * self._delta + self._start
        if self._step == 0:  # numpy's handling of denormal steps (gh-5437)
            return (i / (self.n - 1)) * self._delta + self._start
        return i * self._step + self._start

    def value(self, i: int) -> Any:
        if self.kind == "linear":
            return int(self._linear(i)) if self.integers else _round(self._linear(i))
        if i == 0 or i == self.n - 1:  # numpy.geomspace sets both ends exactly
            return _round(float(self.a if i == 0 else self.b))
        return _round(float(np.power(10.0, np.full(1, self._linear(i)))[0]))

    def __eq__(self, other: object) -> bool:
        if isinstance(other, Spaced):
            return (self.kind, self.a, self.b, self.n) == (other.kind, other.a, other.b, other.n)
        return super().__eq__(other)

    def __hash__(self) -> int:
        return hash((self.kind, self.a, self.b, self.n))

    def __repr__(self) -> str:
        kind = "logspace" if self.kind == "log" else "linspace"
        return f"{kind}[{self.a!r}, {self.b!r}, {self.n}]"


class Along(_Computed):
    """An ``along`` axis's vectors: each magnitude times each direction (normalised),
    directions outermost, each computed when read."""

    numeric = False

    def __init__(self, magnitudes: Sequence[Any], directions: Sequence[tuple[float, ...]]):
        self.magnitudes, self.directions = magnitudes, tuple(directions)
        self.norms = tuple(math.sqrt(sum(x * x for x in d)) for d in self.directions)
        self.per_direction = (
            magnitudes.size if isinstance(magnitudes, _Computed) else len(magnitudes)
        )

    @property
    def size(self) -> int:
        return self.per_direction * len(self.directions)

    def value(self, i: int) -> list[float]:
        d, m = divmod(i, self.per_direction)
        magnitude, norm = self.magnitudes[m], self.norms[d]
        return [float(magnitude * x / norm) for x in self.directions[d]]

    def magnitude_of(self) -> _Indexed:
        """The magnitude of each value, as a sequence like :attr:`Axis.magnitudes`."""
        return _Indexed(self.size, lambda i: float(self.magnitudes[i % self.per_direction]))

    def direction_of(self) -> _Indexed:
        """The direction of each value (as given in the file), like :attr:`Axis.directions`."""
        return _Indexed(self.size, lambda i: self.directions[i // self.per_direction])

    def __repr__(self) -> str:
        return f"along({self.magnitudes!r}, {list(self.directions)!r})"


class _Indexed(_Computed):
    """``size`` values given by a function of their index."""

    def __init__(self, size: int, function: Callable[[int], Any]) -> None:
        self._size, self._function = size, function

    @property
    def size(self) -> int:
        return self._size

    def value(self, i: int) -> Any:
        return self._function(i)


def _along(spec: Any, magnitudes: Sequence[Any], where: str, fail: Fail):
    if not isinstance(magnitudes, Spaced) and not all(_is_number(m) for m in magnitudes):
        fail(f"{where}: takes numeric magnitudes as the axis's values")
    ok = isinstance(spec, list) and spec and all(isinstance(d, list) and d for d in spec)
    if not ok or not all(_is_number(x) for d in spec for x in d):
        fail(f"{where}: expected an array of direction vectors, got {spec!r}")
    for direction in spec:
        norm = math.sqrt(sum(x * x for x in direction))
        if norm == 0 or not math.isfinite(norm):
            fail(f"{where}: {direction!r} is not a direction")
    values = Along(magnitudes, [tuple(float(x) for x in d) for d in spec])
    return values.magnitude_of(), values.direction_of(), values


def read_base(sweep: Sweep, text: str | None = None) -> dict[str, Any]:
    """The parsed TOML table of the base scenario ``text`` (as an axis sets ``base``;
    ``None``: the sweep file's).

    Raises:
        InputError: unreadable, not TOML, or not a valid scenario.
    """
    path = sweep.base_of(text)
    table = read_toml(path)
    scenario_from_dict(copy.deepcopy(table), name=path.stem, base_dir=path.parent, source=str(path))
    return table


def set_key(table: dict[str, Any], key: str, value: Any) -> None:
    """Set the dotted ``key`` (list items by index) of a parsed TOML ``table`` in place,
    creating missing tables on the way.

    Raises:
        InputError: the path runs through a value that is not a table or list, or names a
            list item that does not exist (the message names the part).
    """
    parts = key.split(".")
    node: Any = table
    for depth, part in enumerate(parts):
        last = depth == len(parts) - 1
        here = ".".join(parts[:depth]) or "the scenario"
        if isinstance(node, list):
            if not part.isdigit() or int(part) >= len(node):
                raise InputError(f"{here} has {len(node)} item(s); no item {part!r}")
            index: int | str = int(part)
        elif isinstance(node, dict):
            index = part
            if not last and part not in node:
                if parts[depth + 1].isdigit():
                    raise InputError(f"{'.'.join(parts[: depth + 1])}: no such list to index")
                node[part] = {}
        else:
            raise InputError(f"{here} is a value, not a table or list")
        if last:
            node[index] = copy.deepcopy(value)
        else:
            node = node[index]


def _scenario(sweep: Sweep, bases: dict[str | None, dict[str, Any]], settings) -> Scenario:
    """The base with ``settings`` ((key, value), ...) set, read by the scenario loader.

    ``bases`` holds the parsed base tables read so far, by the text that names them
    (``None``: the file's ``base``); a setting of ``base`` picks one (read once), and
    ``demonstrations.first`` is applied after every other key (see the module)."""
    chosen = dict(settings)
    text = chosen.get(BASE_KEY)
    if text not in bases:
        bases[text] = read_base(sweep, text)
    path = sweep.base_of(text)
    table = copy.deepcopy(bases[text])
    for key, value in settings:
        if key in SWEEP_KEYS:
            continue
        try:
            set_key(table, key, value)
        except InputError as exc:
            raise InputError(f"{key}: {exc}") from None
    if FIRST_KEY in chosen:
        _first(table, chosen[FIRST_KEY])
    return scenario_from_dict(table, name=path.stem, base_dir=path.parent, source=str(path))


def _first(table: dict[str, Any], index: Any) -> None:
    """Move demonstration ``index`` to the front of ``table``'s ``demonstrations.files`` and
    play it back (``playback = 0``).

    Raises:
        InputError: ``index`` is not an index of the files (the message names the key).
    """
    demonstrations = table.setdefault("demonstrations", {})
    files = demonstrations.get("files")
    if not isinstance(files, list):
        raise InputError(f"{FIRST_KEY}: the scenario's demonstrations.files is not an array")
    if isinstance(index, bool) or not isinstance(index, int) or not 0 <= index < len(files):
        raise InputError(
            f"{FIRST_KEY}: expected an index of the {len(files)} demonstrations.files "
            f"(0..{len(files) - 1}), got {index!r}"
        )
    demonstrations["files"] = [files[index], *(f for i, f in enumerate(files) if i != index)]
    demonstrations["playback"] = 0


def check_size(sweep: Sweep, max_variants: int | None = MAX_VARIANTS) -> int:
    """The sweep's number of variants (:attr:`Sweep.size`), from its axes alone.

    Raises:
        InputError: more than ``max_variants`` (``None``: no bound); the message gives the
            count and how it comes about.
    """
    size = sweep.size
    if max_variants is not None and size > max_variants:
        raise InputError(
            f"{sweep.path}: {size:,} variants ({sweep.shape()}) is more than the "
            f"{max_variants:,} a sweep may have (MAX_VARIANTS); --allow-large lifts the bound"
        )
    return size


def resolve(
    sweep: Sweep, runs_dir: str | os.PathLike, *, max_variants: int | None = MAX_VARIANTS
) -> tuple[Variant, ...]:
    """Every variant of ``sweep``, each validated by the scenario loader; ``runs_dir`` is
    the folder that holds the runs (``OUT/runs``), against which ``scenario.toml``'s
    demonstration paths are written (so the hash is that of the file as written).

    Raises:
        InputError: more than ``max_variants`` variants (checked before any is expanded;
            ``None``: no bound), the base scenario is invalid, or a variant is: the message
            names the sweep file, the axis and the variant, then the scenario loader's error.
    """
    check_size(sweep, max_variants)
    return tuple(iter_variants(sweep, runs_dir))


def iter_variants(sweep: Sweep, runs_dir: str | os.PathLike) -> Iterator[Variant]:
    """:func:`resolve`'s variants one at a time, each validated as it comes, with no bound
    on their number (check it first: :func:`check_size`).

    Raises:
        InputError: as :func:`resolve`, when the bad variant is reached.
    """
    bases: dict[str | None, dict[str, Any]] = {None: read_base(sweep)} if not sweep.bases else {}
    run_dir = Path(runs_dir) / "_"  # every run folder sits at this depth
    index = 0
    durations: dict[Path, float] = {}  # per played-back demonstration file, read once
    for choice in sweep.combinations():
        settings = [
            pair for axis, i in zip(sweep.axes, choice, strict=True) for pair in axis.assignments(i)
        ]
        try:
            scenario = _scenario(sweep, bases, settings)
            if known_duration(scenario) is None:  # the demonstration's: its pulses checked
                path = scenario.demonstration_paths()[scenario.demonstrations.playback]
                if path not in durations:
                    durations[path] = run_duration(scenario)
                check_timing(scenario, durations[path])
        except InputError as exc:
            culprit = _culprit(sweep, bases, choice)
            label = _label(sweep.axes, choice)
            which = (  # numbered from 0, as --dry-run and the table's variant column
                f"variant {index}"
                if sweep.repeats == 1
                else f"variants {index}-{index + sweep.repeats - 1}"
            )
            raise InputError(f"{sweep.path}: {culprit}, {which} ({label}): {exc}") from None
        if scenario.seed + sweep.repeats - 1 > SEED_MAX:
            raise InputError(
                f"{sweep.path}: repeats: seed {scenario.seed} + {sweep.repeats - 1} passes "
                "2**63 - 1, the largest seed"
            )
        for repeat in range(sweep.repeats):
            seeded = dataclasses.replace(scenario, seed=scenario.seed + repeat)
            toml = seeded.to_toml(run_dir)
            digest = hashlib.sha256(f"{toml}\n# seed {seeded.seed}\n".encode()).hexdigest()
            yield Variant(
                index=index,
                choice=tuple(choice),
                repeat=repeat,
                scenario=seeded,
                toml=toml,
                hash=digest[:16],
            )
            index += 1


def _culprit(sweep: Sweep, bases: dict[str | None, dict[str, Any]], choice) -> str:
    """Which axis makes a variant invalid: the first that is invalid on its own (on the
    variant's base), else all."""
    settings = [p for a, i in zip(sweep.axes, choice, strict=True) for p in a.assignments(i)]
    base = [(BASE_KEY, text) for key, text in settings if key == BASE_KEY][-1:]
    for n, (axis, i) in enumerate(zip(sweep.axes, choice, strict=True)):
        try:
            _scenario(sweep, bases, base + axis.assignments(i))
        except InputError:
            return f"axis {n + 1} ({axis.name})"
    return "axes " + ", ".join(f"{n + 1} ({a.name})" for n, a in enumerate(sweep.axes))
