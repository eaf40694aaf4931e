"""One variant run in a worker process, from data alone: no path of the driver's machine.

A :class:`Task` carries the resolved scenario as TOML text and names its demonstrations by
SHA-256 (and a plug-in policy's file, :attr:`Task.plugin`); the :data:`Bundle` carries
their bytes (with each task on the local pool, once
through the object store on Ray). The worker writes
them into a temporary folder of the task's own (inside the pool's folder, which the driver
owns and removes, on the local backend: :func:`serve`), points the scenario at them, runs it
and returns an :class:`Outcome`: the summary, or the error, and (with recordings) the review
files' bytes.
The same function serves every backend, so the results do not depend on which one ran them.
On the local backend, :func:`serve` is a pool worker's whole life (see
:mod:`wam_mic.sweeps.pool`).
"""

from __future__ import annotations

import os
import pickle
import signal
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

from wam_mic import _reuse
from wam_mic.errors import InputError
from wam_mic.storage import write_bytes

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

Bundle = dict[str, tuple[str, bytes]]
"""Demonstration files by SHA-256: ``sha256 -> (file name, bytes)``."""


@dataclass(frozen=True)
class Task:
    """What a worker needs to run one variant."""

    hash: str
    """The variant's hash (its run folder's name)."""
    name: str
    """The scenario's name."""
    toml: str
    """The resolved scenario (``scenario.toml``'s text)."""
    demonstrations: tuple[tuple[str, str], ...]
    """Per entry of ``demonstrations.files``: (its text in the scenario, SHA-256)."""
    recordings: bool = False
    """Also return the run's figures and Rerun recording."""
    rate: float = 100.0
    """Recording samples per simulated second, [Hz]."""
    plugin: tuple[str, str] | None = None
    """A plug-in policy's ``(entry, SHA-256 of its file)`` (``policy.entry = "file.py:Name"``),
    its bytes in the bundle as the demonstrations'; ``None`` without one."""

    def digests(self) -> list[str]:
        """The SHA-256 of every file of the bundle the task reads: its demonstrations', then
        its plug-in's."""
        digests = [sha for _, sha in self.demonstrations]
        return digests if self.plugin is None else [*digests, self.plugin[1]]


@dataclass(frozen=True)
class Outcome:
    """What a worker returns for one variant."""

    hash: str
    status: str
    """``"ok"`` (or the summary's own ``status``), ``"bad_input"`` (an
    :class:`~wam_mic.errors.InputError`) or ``"error"`` (any other exception)."""
    elapsed_s: float
    """Wall time of the whole variant in the worker: load, fit, simulate, summarise, [s]."""
    summary: dict[str, Any] | None = None
    """The run's summary (``None`` when it failed)."""
    error: str | None = None
    """One line: what went wrong."""
    files: dict[str, bytes] = field(default_factory=dict)
    """Review files by path relative to the run folder (``figures/fig4.png``,
    ``recording.rrd``), with recordings only."""


_limited = False

_scratch: str | None = None
"""Where :func:`run_task` makes its task's temporary folder: the pool's folder, which the
driver removes (:func:`serve`); ``None``: ``TMPDIR``."""


def initialise(ignore_sigint: bool = True) -> None:
    """Prepare a worker process: one BLAS/OpenMP thread (one run per core, and the same
    floating-point reductions in every worker), and SIGINT left to the driver, which stops
    the workers itself (a terminal's Ctrl-C reaches every process of its group); what the
    variants share (the demonstrations' GMM, the scene) computed once (:mod:`wam_mic._reuse`:
    a run's numbers are the same, bit for bit)."""
    global _limited
    _reuse.enable()
    if ignore_sigint:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        # SIGTERM ends the worker through SystemExit, so that a task's temporary copies
        # of its demonstrations are removed on the way out (the default action would not).
        signal.signal(signal.SIGTERM, _exit_on_sigterm)
    if not _limited:
        for name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
            os.environ.setdefault(name, "1")  # libraries loaded later (scikit-learn's OpenMP)
        import numpy  # noqa: F401  - load the BLAS libraries so that the limit reaches them
        import scipy.linalg  # noqa: F401
        from threadpoolctl import threadpool_limits

        threadpool_limits(limits=1)
        _limited = True


_terminating = False
"""Set by SIGTERM: the SystemExit it raises can be swallowed where Python ignores
exceptions (a ``__del__``, such as a zip file's), so :func:`serve` checks this too."""


def _exit_on_sigterm(signum, frame) -> None:
    global _terminating
    _terminating = True
    raise SystemExit(128 + signal.SIGTERM)


TaskFunction = Callable[[Task, Bundle], Outcome]
"""What a worker calls for each task: :func:`run_task`, or a function of the same shape
that a worker process can import by name."""


def serve(
    connection: Connection, function: TaskFunction | None = None, scratch: str | None = None
) -> None:
    """A local pool worker: take ``(task, bundle)`` messages from ``connection`` one at a
    time; for each, send this process's id (the task is taken), then the task's
    :class:`Outcome` (``function``, default :func:`run_task`). Return when the driver sends
    ``None`` or closes its end. ``scratch``: the driver's temporary folder, in which
    :func:`run_task` makes each task's, so that the driver removes what a killed worker
    leaves."""
    global _scratch
    _scratch = scratch
    initialise()
    function = function or run_task
    while True:
        try:
            message = connection.recv()
        except (EOFError, OSError):
            return
        if message is None:
            return
        task, bundle = message
        try:
            connection.send(os.getpid())
            try:
                outcome = function(task, bundle)
            except Exception as exc:  # a task function other than run_task, which catches all
                outcome = Outcome(task.hash, "error", 0.0, None, _one_line(exc))
            if _terminating:  # its SystemExit was swallowed on the way: stop, as asked
                raise SystemExit(128 + signal.SIGTERM)
            try:
                connection.send(outcome)
            except (pickle.PicklingError, TypeError, AttributeError) as exc:  # nothing sent
                message = f"its outcome could not be sent to the driver: {_one_line(exc)}"
                connection.send(Outcome(task.hash, "error", outcome.elapsed_s, None, message))
        except (BrokenPipeError, ConnectionResetError):
            return  # the driver is gone (stopped): nobody to tell


def _one_line(exc: BaseException) -> str:
    return " ".join(f"{type(exc).__name__}: {exc}".split())


def _materialise(bundle: Bundle, digest: str, folder: Path) -> Path:
    """Write the demonstration ``digest`` into ``folder``; return the file."""
    name, data = bundle[digest]
    return write_bytes(folder / digest[:16] / name, data)


def run_task(task: Task, bundle: Bundle) -> Outcome:
    """Run one variant; every failure is caught and returned as the outcome's status."""
    started = time.perf_counter()
    local: dict[str, str] = {}
    # The demonstrations' copies live as long as the task: removed however it ends, on every
    # backend (a Ray worker, or a pool worker forked from the forkserver, ends without
    # running atexit); a killed pool worker's are in the driver's folder, which it removes.
    with tempfile.TemporaryDirectory(prefix="wam_mic_sweep_", dir=_scratch) as tmp:
        try:
            from wam_mic.experiments.runner import run
            from wam_mic.experiments.scenario import scenario_from_dict

            initialise(ignore_sigint=False)
            local = {
                str(_materialise(bundle, sha, Path(tmp))): text for text, sha in task.demonstrations
            }
            table = tomllib.loads(task.toml)
            table.setdefault("demonstrations", {})["files"] = list(local)
            if task.plugin is not None:  # the plug-in's copy, under its own name
                entry, sha = task.plugin
                copy = _materialise(bundle, sha, Path(tmp))
                table.setdefault("policy", {})["entry"] = f"{copy}:{entry.rpartition(':')[2]}"
                local[str(copy)] = entry.rpartition(":")[0]
            scenario = scenario_from_dict(
                table, name=task.name, base_dir=Path(tmp), source=f"variant {task.hash}"
            )
            # The unperturbed twin only for the figures of a recording: no number reads it.
            result = run(scenario, unperturbed=task.recordings)
            files = _review_files(result, task.rate) if task.recordings else {}
            summary = result.summary
            status = summary.get("status", "ok") if isinstance(summary, dict) else "ok"
            elapsed = time.perf_counter() - started
            return Outcome(task.hash, str(status), elapsed, summary, None, files)
        except InputError as exc:
            status, message = "bad_input", str(exc)
        except Exception as exc:  # a failed variant is recorded; the sweep goes on
            status, message = "error", f"{type(exc).__name__}: {exc}"
    for path, text in local.items():  # name the files as the scenario does, not the copies
        message = message.replace(path, text)
    message = " ".join(message.split())
    return Outcome(task.hash, status, time.perf_counter() - started, None, message)


def _review_files(result, rate: float) -> dict[str, bytes]:
    from wam_mic.review import write_figures, write_recording

    with tempfile.TemporaryDirectory(prefix="wam_mic_review_") as tmp:
        folder = Path(tmp)
        write_figures(result, folder / "figures")
        write_recording(result, folder / "recording.rrd", rate=rate)
        return {
            path.relative_to(folder).as_posix(): path.read_bytes()
            for path in sorted(folder.rglob("*"))
            if path.is_file()
        }
