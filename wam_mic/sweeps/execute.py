"""Run a sweep's variants on a backend, keep each run's outputs, resume what is done.

Backends:

- ``local`` (the default): a :class:`concurrent.futures.ProcessPoolExecutor` of ``workers``
  processes, forked from Python's forkserver where the platform has one (see
  :func:`pool_context`), else spawned; never forked from the driver (MuJoCo's OpenGL and
  ``fork`` from a process that may hold a context or threads do not mix).
- ``ray`` (``pip install 'wam_mic[cluster]'``): a local Ray instance of ``workers`` CPUs,
  its servers on loopback only, its dashboard and usage statistics off (unless Ray was
  imported and configured before); or an existing cluster (``address``), whose nodes need
  wam_mic installed. The demonstrations travel as bytes in Ray's object
  store, so the workers need no shared file system.

Both run :func:`wam_mic.sweeps.worker.run_task` with one BLAS thread, so the results are the
same whatever the backend and the number of workers.

Each variant's outputs go to ``OUT/runs/<hash>/``: ``scenario.toml``, ``variant.json`` (axis
values, seed, status, wall time), the review files with recordings, and ``summary.json``
last, which marks the variant done: a later sweep into the same folder skips it unless its
``status`` is ``"interrupted"`` (or the file is incomplete). A variant that fails gets a
``summary.json`` holding ``status`` (``"bad_input"`` or ``"error"``) and ``error``.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import multiprocessing
import os
import time
from collections import Counter
from collections.abc import Generator, Iterable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tqdm import tqdm

from wam_mic.assets import portable_path
from wam_mic.errors import InputError
from wam_mic.sweeps import worker
from wam_mic.sweeps.spec import Sweep, Variant
from wam_mic.sweeps.worker import Bundle, Outcome, Task

BACKENDS = ("local", "ray")
"""The execution backends."""

RAY_EXTRA = "pip install 'wam_mic[cluster]'"


@dataclass(frozen=True)
class SweepReport:
    """What a sweep did."""

    out_dir: Path
    variants: int
    """Variants in the sweep."""
    skipped: int
    """Variants found done in ``out_dir`` and not run again (identical ones counted once)."""
    ran: int
    """Runs this call made."""
    statuses: dict[str, int]
    """Count of each status among the variants with a summary (``"ok"``, ``"bad_input"``,
    ``"error"``, or a summary's own)."""
    failures: tuple[tuple[int, str, str, str], ...]
    """(index, hash, status, error) of each variant whose status is not ``"ok"``."""
    interrupted: bool
    """SIGINT stopped the sweep; what was done is kept."""
    elapsed_s: float
    """Wall time of the runs, the workers' start and stop included, [s]."""
    backend: str
    workers: int
    files: tuple[Path, ...] = ()
    """The results table and figures written."""
    first_result_s: float | None = None
    last_result_s: float | None = None
    """When the first and the last run returned, from the start of :attr:`elapsed_s`, [s]."""

    @property
    def runs_per_minute(self) -> float | None:
        """Throughput of this call (``None`` when it ran nothing)."""
        if self.ran == 0 or self.elapsed_s <= 0:
            return None
        return 60.0 * self.ran / self.elapsed_s

    @property
    def steady_runs_per_minute(self) -> float | None:
        """Throughput between the first and the last run returned: without the backend's
        start (Ray's ~3 s, the workers' imports) and stop, what a long sweep approaches."""
        if self.ran < 2 or self.first_result_s is None or self.last_result_s is None:
            return None
        span = self.last_result_s - self.first_result_s
        return 60.0 * (self.ran - 1) / span if span > 0 else None


def default_workers() -> int:
    """The number of cores."""
    return os.cpu_count() or 1


def check_backend(backend: str, workers: int | None, address: str | None) -> None:
    """Check the backend options before anything runs or is written.

    Raises:
        InputError: an unknown backend, ``workers < 1``, ``address`` without Ray, or Ray
            not installed.
    """
    if backend not in BACKENDS:
        raise InputError(f"--backend: {backend!r} is not one of {', '.join(BACKENDS)}")
    if workers is not None and workers < 1:
        raise InputError(f"--workers: must be >= 1, got {workers}")
    if address is not None and backend != "ray":
        raise InputError("--address: only with --backend ray")
    if backend == "ray":
        import importlib.util

        if importlib.util.find_spec("ray") is None:
            raise InputError(f"--backend ray: Ray is not installed ({RAY_EXTRA})")


def is_done(run_dir: Path) -> bool:
    """Whether ``run_dir`` holds a complete summary whose status is not ``"interrupted"``."""
    summary = read_summary(run_dir)
    return summary is not None and summary.get("status", "ok") != "interrupted"


def read_summary(run_dir: Path) -> dict[str, Any] | None:
    """``run_dir/summary.json``, or ``None`` when missing or incomplete."""
    try:
        summary = json.loads((run_dir / "summary.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return summary if isinstance(summary, dict) else None


def demonstration_bundle(variants: Iterable[Variant]) -> tuple[Bundle, dict[str, tuple]]:
    """The demonstrations' bytes by SHA-256, and per variant hash its files' (text, sha256).

    Raises:
        InputError: a demonstration file is missing or unreadable.
    """
    bundle: Bundle = {}
    digests: dict[Path, str] = {}
    per_variant: dict[str, tuple] = {}
    for variant in variants:
        entries = []
        paths = variant.scenario.demonstration_paths()
        for text, path in zip(variant.scenario.demonstrations.files, paths, strict=True):
            if path not in digests:
                try:
                    data = path.read_bytes()
                except OSError as exc:
                    raise InputError(
                        f"{text}: demonstration not readable ({exc.strerror})"
                    ) from None
                digests[path] = hashlib.sha256(data).hexdigest()
                bundle[digests[path]] = (path.name, data)
            entries.append((text, digests[path]))
        per_variant[variant.hash] = tuple(entries)
    return bundle, per_variant


def execute(
    sweep: Sweep,
    variants: tuple[Variant, ...],
    out_dir: str | os.PathLike,
    *,
    backend: str = "local",
    workers: int | None = None,
    address: str | None = None,
    recordings: bool = False,
    rate: float = 100.0,
    progress: bool | None = None,
    figures: bool = True,
) -> SweepReport:
    """Run the variants not yet done in ``out_dir``, write each one's outputs, then the
    results table and figures (:mod:`wam_mic.sweeps.table`, :mod:`wam_mic.sweeps.figures`).

    ``progress``: ``None`` shows the bar on a terminal only; ``figures=False`` writes the
    table alone. A ``KeyboardInterrupt`` stops the workers and returns with
    ``interrupted`` set, the finished variants kept and tabulated (no figures).

    Raises:
        InputError: bad backend options, or an unreadable demonstration file.
    """
    from wam_mic.sweeps import table
    from wam_mic.sweeps.figures import write_figures

    check_backend(backend, workers, address)
    workers = workers or default_workers()
    out_dir = Path(out_dir)
    runs_dir = out_dir / "runs"
    by_hash: dict[str, Variant] = {}
    for variant in variants:  # identical variants run once
        by_hash.setdefault(variant.hash, variant)
    todo = [v for v in by_hash.values() if not is_done(runs_dir / v.hash)]
    bundle, entries = demonstration_bundle(todo)
    tasks = [Task(v.hash, v.scenario.name, v.toml, entries[v.hash], recordings, rate) for v in todo]
    runner = (
        _ray(tasks, bundle, workers, address)
        if backend == "ray"
        else _local(tasks, bundle, workers)
    )
    runs_dir.mkdir(parents=True, exist_ok=True)
    ran, interrupted = 0, False
    returned: list[float] = []
    started = time.perf_counter()
    # tqdm's disable=None: a bar on a terminal only.
    disable = None if progress is None else not progress
    bar = tqdm(total=len(tasks), desc=sweep.name, unit="run", disable=disable)
    try:
        with contextlib.closing(runner):
            for outcome in runner:
                returned.append(time.perf_counter() - started)
                record(by_hash[outcome.hash], outcome, runs_dir / outcome.hash)
                ran += 1
                bar.update(1)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        bar.close()
    elapsed = time.perf_counter() - started
    rows = table.rows(sweep, variants, runs_dir)
    written = list(table.write_table(rows, out_dir))
    if figures and not interrupted:
        written += write_figures(sweep, rows, out_dir / "figures")
    statuses = Counter(row["status"] for row in rows)
    failures = tuple(
        (row["variant"], row["hash"], row["status"], row.get("error") or "")
        for row in rows
        if row["status"] != "ok"
    )
    report = SweepReport(
        out_dir=out_dir,
        variants=len(variants),
        skipped=len(by_hash) - len(todo),
        ran=ran,
        statuses=dict(statuses),
        failures=failures,
        interrupted=interrupted,
        elapsed_s=elapsed,
        backend=backend,
        workers=workers,
        files=tuple(written),
        first_result_s=returned[0] if returned else None,
        last_result_s=returned[-1] if returned else None,
    )
    _write_text(out_dir / "sweep.json", json.dumps(_report_json(sweep, report), indent=2) + "\n")
    return report


def record(variant: Variant, outcome: Outcome, run_dir: Path) -> None:
    """Write a variant's outputs into ``run_dir``, ``summary.json`` last."""
    run_dir.mkdir(parents=True, exist_ok=True)
    _write_text(run_dir / "scenario.toml", variant.toml)
    for relative, data in outcome.files.items():
        path = run_dir / relative
        path.parent.mkdir(parents=True, exist_ok=True)
        _write_bytes(path, data)
    if outcome.summary is not None:
        summary = _as_in_driver(outcome.summary, variant)
    else:
        summary = {
            "scenario": variant.scenario.name,
            "seed": variant.seed,
            "status": outcome.status,
            "error": outcome.error,
        }
    facts = {
        "index": variant.index,
        "hash": variant.hash,
        "repeat": variant.repeat,
        "seed": variant.seed,
        "status": outcome.status,
        "error": outcome.error,
        "elapsed_s": outcome.elapsed_s,
    }
    _write_text(run_dir / "variant.json", json.dumps(facts, indent=2) + "\n")
    from wam_mic.experiments.run import summary_json

    _write_text(run_dir / "summary.json", summary_json(summary))


def _as_in_driver(summary: dict[str, Any], variant: Variant) -> dict[str, Any]:
    """The worker's summary with the demonstrations named as the scenario names them (the
    worker ran on copies), as ``wam-mic run`` of the resolved scenario would write it."""
    summary = dict(summary)
    scenario = variant.scenario
    files = list(scenario.demonstrations.files)
    parameters = summary.get("parameters")
    if isinstance(parameters, dict) and isinstance(parameters.get("demonstrations"), dict):
        parameters = {**parameters, "demonstrations": {**parameters["demonstrations"]}}
        parameters["demonstrations"]["files"] = files
        summary["parameters"] = parameters
    recorded = summary.get("demonstrations")
    if isinstance(recorded, list) and len(recorded) == len(files):
        paths = scenario.demonstration_paths()
        summary["demonstrations"] = [
            {**entry, "path": portable_path(path, scenario.base_dir)}
            for entry, path in zip(recorded, paths, strict=True)
        ]
    return summary


def _report_json(sweep: Sweep, report: SweepReport) -> dict[str, Any]:
    return {
        "sweep": sweep.name,
        "description": sweep.description,
        "base": portable_path(sweep.base, report.out_dir),
        "mode": sweep.mode,
        "repeats": sweep.repeats,
        "axes": [
            {"name": a.name, "keys": list(a.keys), "values": len(a.values)} for a in sweep.axes
        ],
        "variants": report.variants,
        "skipped": report.skipped,
        "ran": report.ran,
        "statuses": report.statuses,
        "interrupted": report.interrupted,
        "backend": report.backend,
        "workers": report.workers,
        "elapsed_s": report.elapsed_s,
        "runs_per_minute": report.runs_per_minute,
        "steady_runs_per_minute": report.steady_runs_per_minute,
    }


def _write_text(path: Path, text: str) -> None:
    _write_bytes(path, text.encode("utf-8"))


def _write_bytes(path: Path, data: bytes) -> None:
    """Write beside ``path`` and rename into place: a reader (or a resumed sweep) sees the
    whole file or none, even when SIGINT lands mid-write."""
    tmp = path.with_name(path.name + ".tmp")
    try:
        tmp.write_bytes(data)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def _failed(task: Task, exc: BaseException) -> Outcome:
    message = " ".join(f"{type(exc).__name__}: {exc}".split())
    if isinstance(exc, BrokenProcessPool):
        message = (
            "a worker process died while this variant was running or queued (a crash, or a "
            "script that starts a sweep outside `if __name__ == '__main__':`, which spawned "
            f"workers re-run); {message}"
        )
    return Outcome(task.hash, "error", 0.0, None, message)


PRELOAD = ("wam_mic.sweeps.worker", "wam_mic.experiments.run", "wam_mic.control.impedance")
"""What the forkserver imports once, before it forks any worker: the run's Python layers
(NumPy, SciPy, the policies, the controller) with their compiled kernels loaded, none of
MuJoCo, Pinocchio or OpenGL, which a worker imports itself when its scenario needs them."""


def pool_context() -> multiprocessing.context.BaseContext:
    """How the local pool starts its workers: ``forkserver`` where the platform has it (Linux,
    macOS), else ``spawn``.

    The forkserver is a fresh, single-threaded Python process, started once per driver
    process, that imports :data:`PRELOAD` and then forks each worker on request: a worker is
    ready in ~10 ms instead of the ~0.7 s of a spawned interpreter importing wam_mic again
    (measured on 2 cores: a pool of 2 running 4 unit-mass tasks, 0.67 s spawned, 0.01 s
    forked once the server is up; starting the server costs one spawn, 0.6 s). A worker
    forked from it holds no thread and no OpenGL context of the driver's. Its environment is
    the server's, taken when the first pool of the process started it.
    """
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("spawn")
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(list(PRELOAD))
    return context


def _local(tasks: list[Task], bundle: Bundle, workers: int) -> Generator[Outcome, None, None]:
    """Run ``tasks`` on a process pool (see :func:`pool_context`); yield outcomes as they
    finish."""
    if not tasks:
        return
    context = pool_context()

    def new_pool() -> ProcessPoolExecutor:
        return ProcessPoolExecutor(
            max_workers=min(workers, len(tasks)),
            mp_context=context,
            initializer=worker.initialise,
        )

    pool = new_pool()
    queue = list(reversed(tasks))
    running: dict[Future, Task] = {}
    finished = False
    try:
        while queue or running:
            while queue and len(running) < 2 * workers:  # a short queue: quick to stop
                task = queue.pop()
                # Each task carries its demonstrations: through the pool's queue, whose
                # feeder notices a dead worker, not through the start pipe, on which a large
                # initializer argument blocks forever when a worker dies starting up.
                needed = {sha: bundle[sha] for _, sha in task.demonstrations}
                try:
                    running[pool.submit(worker.run_task, task, needed)] = task
                except BrokenProcessPool:  # a worker died (and took the pool): a new pool
                    pool.shutdown(wait=False, cancel_futures=True)
                    pool = new_pool()
                    running[pool.submit(worker.run_task, task, needed)] = task
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            for future in done:
                task = running.pop(future)
                try:
                    yield future.result()
                except Exception as exc:  # the worker process died during this variant
                    yield _failed(task, exc)
        finished = True
    finally:
        _stop(pool, wait=finished)


def _stop(pool: ProcessPoolExecutor, *, wait: bool) -> None:
    """Shut the pool down; unless ``wait``, end its workers mid-run (a stopped sweep)."""
    if wait:
        pool.shutdown(wait=True)
        return
    # No public way to end a pool's workers before Python 3.14 (terminate_workers).
    processes = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        with contextlib.suppress(Exception):
            process.terminate()


def _ray(
    tasks: list[Task], bundle: Bundle, workers: int, address: str | None
) -> Generator[Outcome, None, None]:
    """Run ``tasks`` as Ray tasks (one CPU each); yield outcomes as they finish."""
    if not tasks:
        return
    # Read when Ray is imported or starts its processes. A local instance's node is
    # 127.0.0.1 and its servers listen on loopback only (Ray's single-machine mode, its
    # default on macOS and Windows); its workers run at the pool's priority, not Ray's
    # default nice 15, which halves their share of a machine that others also load.
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    if address is None:
        os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
        os.environ.setdefault("RAY_worker_niceness", "0")
    import ray

    started_here = not ray.is_initialized()
    if started_here:
        options: dict[str, Any] = {"log_to_driver": False, "logging_level": "WARNING"}
        if address is None:
            options.update(num_cpus=workers, include_dashboard=False)
        ray.init(address=address, **options)
    remote = ray.remote(num_cpus=1, max_retries=0)(worker.run_task)
    pending: list = []
    finished = False
    try:
        shared = ray.put(bundle)  # once, however many tasks read it
        submitted = {remote.remote(task, shared): task for task in tasks}
        pending = list(submitted)
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            for ref in ready:
                try:
                    yield ray.get(ref)
                except Exception as exc:  # the worker died, or Ray failed the task
                    yield _failed(submitted[ref], exc)
        finished = True
    finally:
        if not finished:
            for ref in pending:
                with contextlib.suppress(Exception):
                    ray.cancel(ref, force=True)
        if started_here:
            ray.shutdown()
