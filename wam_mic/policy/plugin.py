"""Plug-in policies: ``[policy] kind = "python"``, loaded from a file or a module, checked.

``entry`` names the plug-in: ``"file.py:Name"`` (a Python file, relative to the scenario's
file, or ``bundled:REL``) or ``"package.module:Name"`` (an importable module). ``Name`` is a
class or a factory; it is called with the scenario's ``[policy] params`` table as keyword
arguments and must return a :class:`~wam_mic.policy.Policy`, which is then fitted on the
scenario's demonstrations. A file is loaded alone, under a module name of its own: it may
import installed packages, not the files beside it.

Everything that can go wrong before the run is an :class:`~wam_mic.errors.InputError` naming
the entry (the CLI's exit 2): a malformed entry, a missing file, module or name, an import
that raises, a constructor that refuses ``params``, an object that does not follow the
protocol, a ``fit`` that raises. At run time :class:`CheckedPolicy` checks every command.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import os
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from wam_mic.assets import resolve_path
from wam_mic.errors import InputError
from wam_mic.policy.command import FIELD_NAMES, ImpedanceCommand
from wam_mic.policy.protocol import Policy

SHAPES: dict[str, tuple[int, ...]] = {
    "x_des": (3,),
    "xd_des": (3,),
    "K_P": (3, 3),
    "K_V": (3, 3),
    "variance": (6,),
    "energy": (3,),
}
"""Each command field's shape for one query (a batch adds a leading axis)."""

CHECKED = ("x_des", "xd_des", "K_P", "K_V")
"""The fields that must be finite; ``variance`` and ``energy`` may be NaN (a policy that has
none)."""

GAINS = ("K_P", "K_V")
"""The gains that must be symmetric positive semidefinite: an impedance, which stores or
dissipates energy; a negative stiffness or damping pushes away and injects it."""

GAIN_RTOL = 1e-9
"""Relative tolerance of that check, on the gain's largest entry: rounding in a plug-in's
own symmetric arithmetic passes, a meaningful asymmetry or negative eigenvalue does not."""


def gain_problems(K: np.ndarray, name: str) -> list[str | None]:
    """Per row of ``K`` (M, 3, 3), finite, what makes it no impedance gain (``None`` when
    it is one): not symmetric, or a negative eigenvalue, beyond :data:`GAIN_RTOL` of its
    largest entry. O(M) 3x3 eigenvalue problems, vectorised: a plug-in's every command
    passes here, once a query at the policy's rate; the messages are made only for rows
    that fail."""
    KT = np.swapaxes(K, -1, -2)
    tolerance = GAIN_RTOL * np.abs(K).max(axis=(-2, -1))
    asymmetry = np.abs(K - KT).max(axis=(-2, -1))
    lowest = 0.5 * np.linalg.eigvalsh(K + KT)[:, 0]
    asymmetric, negative = asymmetry > tolerance, lowest < -tolerance
    if not (asymmetric.any() or negative.any()):
        return [None] * len(K)
    problems: list[str | None] = [None] * len(K)
    for row in np.flatnonzero(asymmetric | negative).tolist():
        if asymmetric[row]:
            problems[row] = f"{name} is not symmetric (|{name} - {name}^T| = {asymmetry[row]:.3g})"
        else:
            problems[row] = (
                f"{name} is not positive semidefinite (an eigenvalue of {lowest[row]:.3g}: it "
                "pushes away, injecting energy)"
            )
    return problems


def _plain_impedance_gain(K: np.ndarray) -> bool:
    """Whether one finite gain ``K`` (3, 3) passes :func:`gain_problems`, decided in Python
    floats: a single query's check, at the policy's rate, then costs a few microseconds, not
    the batched eigenvalue problem's tens. Symmetric within :data:`GAIN_RTOL` of its largest
    entry, and ``sym(K) + GAIN_RTOL max|K| I`` with every principal minor >= 0 (a symmetric
    matrix is positive semidefinite exactly then), which is ``lambda_min >= -tolerance``. A
    ``False`` goes to :func:`gain_problems` for its verdict and its message."""
    (a, b, c), (d, e, f), (g, h, i) = K.tolist()
    tolerance = GAIN_RTOL * max(
        abs(a), abs(b), abs(c), abs(d), abs(e), abs(f), abs(g), abs(h), abs(i)
    )
    if abs(b - d) > tolerance or abs(c - g) > tolerance or abs(f - h) > tolerance:
        return False
    b, c, f = 0.5 * (b + d), 0.5 * (c + g), 0.5 * (f + h)
    a, e, i = a + tolerance, e + tolerance, i + tolerance
    minors = (a, e, i, a * e - b * b, a * i - c * c, e * i - f * f)
    determinant = a * (e * i - f * f) - b * (b * i - f * c) + c * (b * f - e * c)
    return min(minors) >= 0.0 and determinant >= 0.0


def _one_line(exc: BaseException) -> str:
    return " ".join(f"{type(exc).__name__}: {exc}".split())


def split_entry(entry: str) -> tuple[str, str]:
    """``(target, name)`` of ``"target:Name"``; ``target`` ends in ``.py`` for a file.

    Raises:
        InputError: not of the form ``file.py:Name`` or ``package.module:Name``.
    """
    target, sep, name = entry.rpartition(":")
    module_like = target.endswith(".py") or all(p.isidentifier() for p in target.split("."))
    if not sep or not target or not name.isidentifier() or not module_like:
        raise InputError(
            f"entry: {entry!r} is not of the form 'file.py:Name' or 'package.module:Name'"
        )
    return target, name


def entry_file(entry: str, base_dir: Path) -> Path | None:
    """The file a ``file.py:Name`` entry names (resolved against ``base_dir``, the
    scenario's folder), ``None`` for a module entry.

    Raises:
        InputError: a malformed entry (:func:`split_entry`).
    """
    target, _ = split_entry(entry)
    return resolve_path(target, base_dir) if target.endswith(".py") else None


def module_sources(entry: str) -> list[Path]:
    """The source files behind a ``package.module:Name`` entry, found without importing
    anything: every file under the folder(s) of its top-level package (``__pycache__``
    excepted), or the top-level module's own file; sorted. Empty for a built-in module, and
    for a ``file.py:Name`` entry (whose one file :func:`entry_file` names).

    What a module's result depends on beyond them (other packages it imports, the
    interpreter) is not among them.

    Raises:
        InputError: a malformed entry, or no module of that top-level name on ``sys.path``.
    """
    target, _ = split_entry(entry)
    if target.endswith(".py"):
        return []
    top = target.split(".")[0]
    try:
        spec = importlib.util.find_spec(top)
    except (ImportError, ValueError) as exc:
        raise InputError(f"entry: {entry!r}: finding {top} raised {_one_line(exc)}") from None
    if spec is None:
        raise InputError(f"entry: {entry!r}: no module named {top!r}")
    if spec.submodule_search_locations:
        return sorted(
            path
            for folder in spec.submodule_search_locations
            for path in Path(folder).rglob("*")
            if path.is_file() and "__pycache__" not in path.parts
        )
    origin = Path(spec.origin) if spec.origin else None
    return [origin] if origin is not None and origin.is_file() else []


def module_sha256(entry: str) -> str:
    """SHA-256 of the files of :func:`module_sources` (each one's path relative to the
    folder that holds them all, its size, then its bytes): what changes when the module's
    code does. Reads them all: O(total bytes).

    Raises:
        InputError: as :func:`module_sources`, or a file that cannot be read.
    """
    paths = module_sources(entry)
    root = Path(os.path.commonpath([p.parent for p in paths])) if paths else Path()
    digest = hashlib.sha256()
    for path in paths:
        try:
            data = path.read_bytes()
        except OSError as exc:
            raise InputError(f"entry: {entry!r}: {path} not readable ({exc.strerror})") from None
        name = path.relative_to(root).as_posix().encode("utf-8")
        digest.update(name + b"\0" + str(len(data)).encode() + b"\0" + data)
    return digest.hexdigest()


def load_entry(entry: str, base_dir: Path) -> tuple[Any, Path | None]:
    """The object ``entry`` names and the file it came from (a module's ``__file__``, if it
    has one).

    Raises:
        InputError: naming the entry: malformed, no such file or module, its import raised,
            or it has no such name.
    """
    target, name = split_entry(entry)
    path = entry_file(entry, base_dir)
    if path is not None:
        if not path.is_file():
            raise InputError(f"entry: {entry!r}: no such file {path}")
        module_name = f"wam_mic_plugin_{abs(hash(str(path))):x}_{path.stem}"
        spec = importlib.util.spec_from_file_location(module_name, path)
        if spec is None or spec.loader is None:
            raise InputError(f"entry: {entry!r}: {path} cannot be loaded as Python")
        module = importlib.util.module_from_spec(spec)
        sys.modules[module_name] = module  # dataclasses and pickling look the module up
        try:
            spec.loader.exec_module(module)
        except Exception as exc:
            del sys.modules[module_name]
            raise InputError(
                f"entry: {entry!r}: loading {path.name} raised {_one_line(exc)}"
            ) from None
    else:
        try:
            module = importlib.import_module(target)
        except ModuleNotFoundError as exc:
            raise InputError(f"entry: {entry!r}: no module named {exc.name!r}") from None
        except Exception as exc:
            raise InputError(
                f"entry: {entry!r}: importing {target} raised {_one_line(exc)}"
            ) from None
        file = getattr(module, "__file__", None)
        path = Path(file) if file else None
    if not hasattr(module, name):
        raise InputError(f"entry: {entry!r}: {target} has no {name!r}")
    return getattr(module, name), path


def build_plugin(
    entry: str, params: Mapping[str, Any], base_dir: Path, demonstrations: Sequence
) -> tuple[Policy, Path | None]:
    """The plug-in policy, constructed with ``params`` and fitted on ``demonstrations``, and
    the file it came from.

    Raises:
        InputError: naming the entry (see the module).
    """
    factory, path = load_entry(entry, base_dir)
    if not callable(factory):
        raise InputError(f"entry: {entry!r}: {type(factory).__name__} object is not callable")
    try:
        policy = factory(**dict(params))
    except Exception as exc:
        raise InputError(
            f"entry: {entry!r}: constructing it with params {dict(params)!r} raised "
            f"{_one_line(exc)}"
        ) from None
    if not isinstance(policy, Policy):
        missing = [m for m in ("fit", "__call__") if not callable(getattr(policy, m, None))]
        raise InputError(
            f"entry: {entry!r}: {type(policy).__name__} does not follow wam_mic.policy.Policy "
            f"(it has no {' and no '.join(missing)})"
        )
    try:
        fitted = policy.fit(tuple(demonstrations))
    except Exception as exc:
        raise InputError(f"entry: {entry!r}: fit(demonstrations) raised {_one_line(exc)}") from None
    if not isinstance(fitted, Policy):
        raise InputError(
            f"entry: {entry!r}: fit(demonstrations) returned {type(fitted).__name__}, not a "
            "policy (return self)"
        )
    return fitted, path


class CheckedPolicy:
    """A plug-in policy behind a check of every command it returns.

    A command is invalid if it is not an :class:`ImpedanceCommand`, if a field is complex
    or has the wrong shape (:data:`SHAPES`; a batch's rows as many as its inputs), if one
    of :data:`CHECKED` is not finite, if ``K_P`` or ``K_V`` is not symmetric positive
    semidefinite (:func:`gain_problems`), or if the call raised. An invalid command is replaced by
    the fallback: zero stiffness and damping (no impedance force, what the WAM's controller
    commands in the task space when it falls back to gravity compensation), ``x_des`` held
    at the last valid command's (``hold`` before any), ``xd_des = 0``. :attr:`faults` counts
    the replaced commands and :attr:`first_fault` says what was wrong with the first; the
    run reports them and is then degraded.

    A hand batch (M, 3) goes to the plug-in's ``batch`` if it has one, else row by row to
    its ``__call__``.

    Args:
        policy: the fitted plug-in.
        hold: the fallback's ``x_des`` before any valid command, (3,) [m].
        source: the file the plug-in came from (:func:`build_plugin`), for the record.
    """

    def __init__(self, policy: Policy, hold: np.ndarray, source: Path | None = None) -> None:
        self.policy = policy
        self.source = source
        batch = getattr(policy, "batch", None)
        self._batch = batch if callable(batch) else None
        self._held = np.array(hold, dtype=float)
        self.faults = 0
        """Commands replaced by the fallback so far."""
        self.first_fault: str | None = None
        """What was wrong with the first replaced command."""

    def _fault(self, problem: str, count: int = 1) -> None:
        self.faults += count
        if self.first_fault is None:
            self.first_fault = problem

    def _fallback(self, x_des: np.ndarray) -> ImpedanceCommand:
        zero = np.zeros((3, 3))
        return ImpedanceCommand(x_des.copy(), np.zeros(3), zero, zero.copy())

    def __call__(self, hand) -> ImpedanceCommand:
        hand = np.asarray(hand, dtype=float)
        if hand.ndim == 1:
            return self._one(hand)
        if self._batch is None:
            return ImpedanceCommand.concatenate([self._one(h) for h in hand])
        return self._many(hand)

    def _one(self, hand: np.ndarray) -> ImpedanceCommand:
        try:
            command, problem = _checked(self.policy(hand), ())
        except Exception as exc:
            command, problem = None, f"__call__ raised {_one_line(exc)}"
        if command is None:
            self._fault(str(problem))
            return self._fallback(self._held)
        self._held = command.x_des
        return command

    def _many(self, hand: np.ndarray) -> ImpedanceCommand:
        assert self._batch is not None
        n = len(hand)
        try:
            command, problem = _checked(self._batch(hand), (n,), rows=True)
        except Exception as exc:
            command, problem = None, f"batch raised {_one_line(exc)}"
        if command is None:  # nothing usable: every row falls back
            self._fault(f"batch: {problem}", n)
            return ImpedanceCommand.concatenate([self._fallback(self._held)] * n)
        problems = _row_problems(command, n)
        bad = np.array([problem is not None for problem in problems])
        if bad.any():
            first = int(np.flatnonzero(bad)[0])
            self._fault(f"batch: row {first}: {problems[first]}", int(bad.sum()))
            fields = {f: np.array(getattr(command, f)) for f in FIELD_NAMES}
            held = self._held
            for row in range(n):
                if bad[row]:
                    fields["x_des"][row], fields["xd_des"][row] = held, 0.0
                    fields["K_P"][row] = fields["K_V"][row] = 0.0
                else:
                    held = fields["x_des"][row]
            command = ImpedanceCommand(**fields)
        self._held = np.array(command.x_des[-1])
        return command


def _checked(command: Any, lead: tuple[int, ...], rows: bool = False):
    """``(command as float64 arrays, None)`` if ``command`` is valid for ``lead`` leading
    axes, else ``(None, what is wrong)``; with ``rows``, finiteness is left to the caller
    (row by row)."""
    if not isinstance(command, ImpedanceCommand):
        return None, f"returned {type(command).__name__}, not an ImpedanceCommand"
    fields = {}
    for name in FIELD_NAMES:
        raw = getattr(command, name)
        if np.iscomplexobj(raw):  # float() would drop the imaginary part with a warning
            return None, f"{name} is complex, not real"
        try:
            value = np.asarray(raw, dtype=float)
        except (TypeError, ValueError) as exc:
            return None, f"{name} is not numeric ({_one_line(exc)})"
        if value.shape != (*lead, *SHAPES[name]):
            return None, f"{name} has shape {value.shape}, expected {(*lead, *SHAPES[name])}"
        fields[name] = value
    if not rows:
        for name in CHECKED:
            if not np.all(np.isfinite(fields[name])):
                return None, f"{name} is not finite"
        for name in GAINS:
            if _plain_impedance_gain(fields[name]):
                continue
            problem = gain_problems(fields[name][None], name)[0]
            if problem is not None:
                return None, problem
    return ImpedanceCommand(**fields), None


def _row_problems(command: ImpedanceCommand, n: int) -> list[str | None]:
    """Per row of a batch of ``n`` commands, the first reason it is invalid (``None`` if
    it is valid): a field of :data:`CHECKED` not finite, or a gain of :data:`GAINS` that is
    no impedance (:func:`gain_problems`, asked of the finite rows)."""
    problems: list[str | None] = [None] * n
    for name in CHECKED:
        finite = np.all(np.isfinite(getattr(command, name)).reshape(n, -1), axis=1)
        for bad in np.flatnonzero(~finite).tolist():
            problems[bad] = problems[bad] or f"{name} is not finite"
    good = [row for row in range(n) if problems[row] is None]
    for name in GAINS:
        gains = np.asarray(getattr(command, name))[good]
        for row, problem in zip(good, gain_problems(gains, name), strict=True):
            problems[row] = problems[row] or problem
    return problems
