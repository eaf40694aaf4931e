"""Run a sweep's variants on a backend, keep each run's outputs, resume what is done.

Backends:

- ``local`` (the default): ``workers`` processes of :mod:`wam_mic.sweeps.pool`, started from
  Python's forkserver where the platform has one, else spawned; a worker that dies (SIGKILL,
  a crash) is replaced, and only the variant it was running is charged: it runs once more,
  and is recorded as an ``"error"`` only if its worker dies again.
- ``ray`` (``pip install 'wam_mic[cluster]'``): a local Ray instance of ``workers`` CPUs,
  its servers on loopback only, its dashboard and usage statistics off (unless Ray was
  imported and configured before); or an existing cluster (``address``, checked to answer
  before Ray is asked to connect: :func:`check_address`), whose nodes need wam_mic
  installed. An address that accepts connections but sends no gRPC greeting is exit 2 in
  one line within :data:`ADDRESS_TIMEOUT_S`; a gRPC server that greets but where Ray never
  connects ends the process with exit 2 and one line after :data:`RAY_CONNECT_TIMEOUT_S`
  (Ray itself would retry for many minutes). The demonstrations travel as bytes in Ray's
  object store, so the workers need no shared file system. Ray runs a task again once if
  its worker dies.

Both run :func:`wam_mic.sweeps.worker.run_task` with one BLAS thread, so the results are the
same whatever the backend and the number of workers.

The output folder is locked for the whole sweep (:func:`wam_mic.storage.folder_lock`, the
lock ``wam-mic run`` takes too: two sweeps, or a run and a sweep, never write one folder at
once) and claimed as a sweep's before anything is written into it
(:func:`wam_mic.storage.claim_folder`): absent, empty, or a folder wam_mic wrote as a sweep.
Each variant's outputs go to ``OUT/runs/<hash>/``: ``scenario.toml``, ``variant.json``
(axis values, seed, status, wall time, and the run's inputs), the review files with
recordings, and ``summary.json`` last, which marks the variant done. Every file is written
whole or not at all (:mod:`wam_mic.storage`).

A result is reused only if every input is the same. A variant's inputs
(:func:`variant_inputs`) are its ``scenario.toml`` text, the SHA-256 of each demonstration
file's bytes (and of a plug-in policy's file, or a module entry's package sources), its seed
and the wam_mic version;
``variant.json`` records those it ran with.
A later sweep into the same folder runs a variant again when its summary is missing or
incomplete, when its status is ``"error"`` or ``"interrupted"`` (:data:`RETRIED`), or when
its recorded inputs differ from the files now (saying which: :func:`input_changes`). A
variant that fails gets a ``summary.json`` holding ``status`` (``"bad_input"`` or
``"error"``) and ``error``. The results table holds the variants whose recorded inputs are
the current ones.

At the end of each call the table is written, then what is drawn from it: the figures
(unless ``figures=False``) and the frontier study's table, unless the sweep was stopped;
then ``sweep.json``, which lists those files (``"derived"``, relative to the folder). A file
that the previous ``sweep.json`` listed (a name of the form :data:`DERIVED_NAME`) and this
call did not write again no longer describes the table, and is removed
(:func:`_write_report`): nothing else is, and a ``sweep.json`` without the list removes
nothing; ``figures/`` goes only if that leaves it empty. A call stopped while it draws
leaves the previous ``sweep.json`` in place, whose list the next call removes.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import json
import os
import re
import signal
import socket
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable, Generator, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tqdm import tqdm

from wam_mic.assets import portable_path
from wam_mic.demos.format import load_demonstration
from wam_mic.errors import InputError
from wam_mic.policy.plugin import module_sha256
from wam_mic.storage import (
    RUN_FIGURES,
    claim_folder,
    folder_lock,
    storage_error,
    write_bytes,
    write_text,
)
from wam_mic.sweeps import table, worker
from wam_mic.sweeps.pool import check_main_importable, run_local
from wam_mic.sweeps.results import input_changes, read_facts, read_summary
from wam_mic.sweeps.spec import Sweep, Variant
from wam_mic.sweeps.worker import Bundle, Outcome, Task, TaskFunction

BACKENDS = ("local", "ray")
"""The execution backends."""

RAY_EXTRA = "pip install 'wam_mic[cluster]'"

RETRIED = ("error", "interrupted")
"""Statuses of a finished variant that a later sweep into the same folder runs again."""

DERIVED_NAME = re.compile(r"figures/[A-Za-z0-9._-]+\.(png|svg)|frontier\.(csv|md)")
"""The form of a file drawn from the results table that ``sweep.json`` lists, relative to
the sweep's folder: a figure (what :func:`wam_mic.sweeps.figures.write_figures` and the
frontier study name theirs) or the frontier study's table. Only a name of this form is ever
removed, so an edited ``sweep.json`` cannot reach anything else."""

ADDRESS_TIMEOUT_S = 5.0
"""How long :func:`check_address` waits for a Ray cluster's address to accept a
connection and greet it, [s] (:data:`RAY_CONNECT_TIMEOUT_S` when that is shorter)."""

RAY_CONNECT_TIMEOUT_ENV = "WAM_MIC_RAY_CONNECT_TIMEOUT"
"""The environment variable that sets :data:`RAY_CONNECT_TIMEOUT_S` (read at import)."""


def _connect_timeout(default: float = 25.0) -> float:
    """:data:`RAY_CONNECT_TIMEOUT_ENV`'s value, ``default`` when unset or not a positive
    finite number of seconds."""
    try:
        value = float(os.environ.get(RAY_CONNECT_TIMEOUT_ENV, default))
    except ValueError:
        return default
    return value if 0 < value < float("inf") else default


RAY_CONNECT_TIMEOUT_S = _connect_timeout()
"""How long ``ray.init`` may take to connect to an existing cluster (``--address``) before
the process ends with exit 2 and one line, [s]: 25 by default, within the 30 s the CLI
promises; :data:`RAY_CONNECT_TIMEOUT_ENV` sets it (tests use a few seconds). Ray retries
in C++ and holds the main thread meanwhile, so a watchdog thread ends the process
(``os._exit``)."""

Say = Callable[[str], None]
"""Receives a line of news for the user (which variants run again, and why)."""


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
    """Count of each status among the variants with a summary of the current inputs
    (``"ok"``, ``"bad_input"``, ``"error"``, or a summary's own)."""
    failures: tuple[tuple[int, str, str, str], ...]
    """(index, hash, status, error) of each variant whose status is not ``"ok"``."""
    interrupted: bool
    """One of ``interrupts`` (SIGINT's ``KeyboardInterrupt`` by default) stopped the sweep;
    what was done is kept and tabulated."""
    elapsed_s: float
    """Wall time of the runs, the workers' start and stop included, [s]."""
    backend: str
    workers: int
    files: tuple[Path, ...] = ()
    """The results table and figures written."""
    removed: tuple[Path, ...] = ()
    """The files drawn from the table (figures, the frontier study's table) that an earlier
    call wrote (its ``sweep.json`` lists them) and this one did not write again, so removed:
    they described an earlier table."""
    first_result_s: float | None = None
    last_result_s: float | None = None
    """When the first and the last run returned, from the start of :attr:`elapsed_s`, [s]."""
    rerun: tuple[tuple[int, str, str], ...] = ()
    """(index, hash, why) of each variant done before with other inputs, so run again."""
    retried: int = 0
    """Variants run again because they had ended in ``"error"`` or ``"interrupted"``."""
    stopped_by: type[BaseException] | None = field(default=None, compare=False)
    """The exception that stopped the sweep, when :attr:`interrupted`."""
    hashes: tuple[str, ...] = ()
    """Each variant's hash, in order (identical variants share one, and run once)."""
    steady_loop_s: float | None = None
    """The sum of the loop times (``summary.json``'s ``wall_time_s``: the simulation
    alone) of the runs :attr:`steady_runs_per_minute` counts (all this call made but the
    first to return, whose loop ran cold), [s]; ``None`` unless every one has one."""

    @property
    def runs_per_minute(self) -> float | None:
        """Throughput of this call (``None`` when it ran nothing)."""
        if self.ran == 0 or self.elapsed_s <= 0:
            return None
        return 60.0 * self.ran / self.elapsed_s

    @property
    def steady_runs_per_minute(self) -> float | None:
        """Throughput between the first and the last run returned: without the backend's
        start and stop, what a long sweep approaches."""
        if self.ran < 2 or self.first_result_s is None or self.last_result_s is None:
            return None
        span = self.last_result_s - self.first_result_s
        return 60.0 * (self.ran - 1) / span if span > 0 else None

    @property
    def loop_bound_runs_per_minute(self) -> float | None:
        """The throughput if a run cost its loop alone: the runs that
        :attr:`steady_runs_per_minute` counts over the sum of their loop times spread on the
        workers (as many as there are such runs, at most)."""
        if self.steady_loop_s is None or self.steady_loop_s <= 0 or self.ran < 2:
            return None
        counted = self.ran - 1
        return 60.0 * counted * min(self.workers, counted) / self.steady_loop_s

    @property
    def loop_bound_ratio(self) -> float | None:
        """:attr:`steady_runs_per_minute` over :attr:`loop_bound_runs_per_minute`: the share
        of a run's cost, once the workers are up, that is its loop (1 when loading, fitting,
        building the scene, summarising and the hand-over to the driver cost nothing)."""
        steady, bound = self.steady_runs_per_minute, self.loop_bound_runs_per_minute
        return None if steady is None or bound is None else steady / bound


def default_workers() -> int:
    """The number of cores."""
    return os.cpu_count() or 1


def check_backend(backend: str, workers: int | None, address: str | None) -> None:
    """Check the backend options before anything runs or is written.

    Raises:
        InputError: an unknown backend, ``workers < 1``, ``address`` without Ray, Ray not
            installed, or an ``address`` where nothing answers (:func:`check_address`).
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
        if address is not None:
            check_address(address)


def parse_address(address: str) -> tuple[str, int] | None:
    """The host and port of a Ray cluster's ``address``: ``HOST:PORT``,
    ``ray://HOST:PORT`` (Ray Client) or ``[IPv6]:PORT``; ``None`` for ``auto`` and
    ``local``, which Ray resolves on this machine.

    Raises:
        InputError: any other form, or a port outside 1-65535.
    """
    if address in ("auto", "local"):
        return None
    host, colon, port = address.removeprefix("ray://").rpartition(":")
    if host.startswith("[") and host.endswith("]"):
        host = host[1:-1]
    if not colon or not host or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise InputError(
            f"--address: expected HOST:PORT (a Ray head's GCS port), ray://HOST:PORT or "
            f"auto, got {address!r}"
        )
    return host, int(port)


HTTP2_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + bytes([0, 0, 0, 4, 0, 0, 0, 0, 0])
"""An HTTP/2 client's connection preface and an empty SETTINGS frame (RFC 9113, 3.4): what
a gRPC client sends first. A gRPC server (a Ray head's GCS, a Ray Client server) answers
with a SETTINGS frame of its own."""


def check_address(
    address: str, timeout_s: float = min(ADDRESS_TIMEOUT_S, RAY_CONNECT_TIMEOUT_S)
) -> None:
    """Check that a gRPC server answers at a Ray cluster's ``address`` (see
    :func:`parse_address`) within ``timeout_s`` [s], before Ray is asked to connect: Ray
    itself retries an address where nothing answers for many minutes, or reports a port that
    accepts connections and then says nothing as an authentication error.

    The check opens one TCP connection, sends the HTTP/2 preface (:data:`HTTP2_PREFACE`)
    and waits for the server's first frame header, a SETTINGS frame (type 4); it proves
    the port speaks gRPC, not that it is Ray's. Under Ray's TLS (``RAY_USE_TLS`` set to
    ``1`` or ``true``) the gRPC is inside TLS, so only the TCP connection is checked.

    Raises:
        InputError: a malformed address, an unknown host, nothing accepting connections, or
            a peer that closes, stays silent for ``timeout_s`` or answers anything but
            HTTP/2.
    """
    parsed = parse_address(address)
    if parsed is None:
        return
    host, port = parsed
    deadline = time.monotonic() + timeout_s
    answer = b""
    connected = False
    try:
        with socket.create_connection((host, port), timeout=timeout_s) as connection:
            connected = True
            if _ray_tls():
                return
            connection.sendall(HTTP2_PREFACE)
            while len(answer) < 9:
                connection.settimeout(max(deadline - time.monotonic(), 1e-3))
                chunk = connection.recv(9 - len(answer))
                if not chunk:
                    break
                answer += chunk
    except socket.gaierror as exc:
        raise InputError(f"--address {address}: unknown host {host!r} ({exc.strerror})") from None
    except TimeoutError:
        if connected:
            raise InputError(
                f"--address {address}: no Ray cluster answered within {timeout_s:g} s (the "
                "port accepts connections but sends no gRPC greeting); is it the head "
                "node's GCS port?"
            ) from None
        raise InputError(
            f"--address {address}: nothing answered within {timeout_s:g} s; is the Ray "
            "cluster up (`ray start --head`) and the port open?"
        ) from None
    except OSError as exc:
        reason = (exc.strerror or str(exc)).lower()
        raise InputError(
            f"--address {address}: no Ray cluster there ({reason}); start one with "
            "`ray start --head`, or check the address"
        ) from None
    if len(answer) < 9:
        raise InputError(
            f"--address {address}: no Ray cluster there (the port closed the connection "
            "without a gRPC greeting); check the address"
        )
    if answer[3] != 4:
        raise InputError(
            f"--address {address}: no Ray cluster there (the port answers, but not in "
            "HTTP/2, which Ray's gRPC speaks); check the address"
        )


def _ray_tls() -> bool:
    """Whether Ray is set to speak TLS on its gRPC channels (``RAY_USE_TLS``)."""
    return os.environ.get("RAY_USE_TLS", "0").strip().lower() in ("1", "true")


@functools.cache
def wam_mic_version() -> str:
    """The installed wam_mic's version (``"unknown"`` when it is not installed)."""
    from importlib import metadata

    try:
        return metadata.version("wam_mic")
    except metadata.PackageNotFoundError:
        return "unknown"


def is_done(run_dir: Path, inputs: dict[str, Any] | None = None) -> bool:
    """Whether ``run_dir`` holds a complete summary whose status is not one of
    :data:`RETRIED` and, when ``inputs`` are given, whose recorded inputs are those."""
    summary = read_summary(run_dir)
    if summary is None or summary.get("status", "ok") in RETRIED:
        return False
    return inputs is None or not input_changes(_recorded_inputs(run_dir), inputs)


def _recorded_inputs(run_dir: Path) -> Any:
    facts = read_facts(run_dir)
    return None if facts is None else facts.get("inputs")


def variant_inputs(
    variant: Variant, digests: Mapping[Path, str], modules: dict[str, str] | None = None
) -> dict[str, Any]:
    """What ``variant``'s result depends on: the SHA-256 of its ``scenario.toml`` text, its
    seed, each demonstration file (as the scenario names it) with the SHA-256 of its bytes
    (``digests``, by resolved path), the wam_mic version, and a plug-in policy's code: its
    file's SHA-256 (``digests``), or for a module entry that of its package's sources
    (:func:`wam_mic.policy.plugin.module_sha256`, memoised in ``modules`` by entry).

    Raises:
        InputError: a module entry names no module on ``sys.path``.
    """
    paths = variant.scenario.demonstration_paths()
    inputs = {
        "scenario_sha256": hashlib.sha256(variant.toml.encode("utf-8")).hexdigest(),
        "seed": variant.seed,
        "demonstrations": [
            {"file": text, "sha256": digests[path]}
            for text, path in zip(variant.scenario.demonstrations.files, paths, strict=True)
        ],
        "wam_mic": wam_mic_version(),
    }
    policy = variant.scenario.policy
    plugin = variant.scenario.policy_file()
    if plugin is not None:  # a plug-in policy's file, as the scenario names it
        inputs["policy_file"] = {"entry": policy.entry, "sha256": digests[plugin]}
    elif policy.kind == "python":  # a module entry: the code its workers import
        memo = {} if modules is None else modules
        if policy.entry not in memo:
            memo[policy.entry] = module_sha256(policy.entry)
        inputs["policy_module"] = {"entry": policy.entry, "sha256": memo[policy.entry]}
    return inputs


def _input_files(variant: Variant) -> list[tuple[str, Path]]:
    """``(text, path)`` of each file a variant reads: its demonstrations, then a plug-in
    policy's file (``policy.entry = "file.py:Name"``), each as the scenario names it."""
    scenario = variant.scenario
    files = list(zip(scenario.demonstrations.files, scenario.demonstration_paths(), strict=True))
    plugin = scenario.policy_file()
    if plugin is not None:
        files.append((f"policy.entry {scenario.policy.entry!r}", plugin))
    return files


def _read_demonstrations(variants: Iterable[Variant]) -> dict[Path, tuple[str, bytes]]:
    """Each demonstration file the variants name, and each plug-in policy's file, read once:
    ``path -> (sha256, bytes)``.

    Raises:
        InputError: a demonstration file (or a plug-in's) is missing or unreadable.
    """
    files: dict[Path, tuple[str, bytes]] = {}
    for variant in variants:
        for text, path in _input_files(variant):
            if path in files:
                continue
            try:
                data = path.read_bytes()
            except OSError as exc:
                what = "file" if text.startswith("policy.entry") else "demonstration"
                raise InputError(f"{text}: {what} not readable ({exc.strerror})") from None
            files[path] = (hashlib.sha256(data).hexdigest(), data)
    return files


def _bundle(
    variants: Iterable[Variant],
    files: Mapping[Path, tuple[str, bytes]],
    plugins: dict[str, tuple[str, str]] | None = None,
) -> tuple[Bundle, dict[str, tuple]]:
    """The files' bytes by SHA-256 and per variant hash its demonstrations' (text, sha256);
    ``plugins`` receives per variant hash its plug-in's (entry, sha256), if it has one."""
    bundle: Bundle = {}
    per_variant: dict[str, tuple] = {}
    for variant in variants:
        plugin = variant.scenario.policy_file()
        if plugin is not None:
            digest, data = files[plugin]
            bundle[digest] = (plugin.name, data)
            if plugins is not None:
                plugins[variant.hash] = (variant.scenario.policy.entry, digest)
        entries = []
        paths = variant.scenario.demonstration_paths()
        for text, path in zip(variant.scenario.demonstrations.files, paths, strict=True):
            digest, data = files[path]
            bundle[digest] = (path.name, data)
            entries.append((text, digest))
        per_variant[variant.hash] = tuple(entries)
    return bundle, per_variant


def demonstration_bundle(variants: Iterable[Variant]) -> tuple[Bundle, dict[str, tuple]]:
    """The demonstrations' bytes (and a plug-in policy's file's) by SHA-256, and per variant
    hash its demonstrations' (text, sha256).

    Raises:
        InputError: a demonstration file is missing or unreadable.
    """
    variants = list(variants)
    return _bundle(variants, _read_demonstrations(variants))


@dataclass(frozen=True)
class Plan:
    """Which of a sweep's variants run, and what each depends on."""

    todo: tuple[Variant, ...]
    """The variants to run (identical ones once), in sweep order."""
    done: tuple[Variant, ...]
    """The variants done before with the same inputs (identical ones once)."""
    inputs: dict[str, dict[str, Any]]
    """Every variant's inputs now (:func:`variant_inputs`), by hash."""
    rerun: tuple[tuple[Variant, str], ...]
    """The variants done before with other inputs, and how they differ."""
    retried: tuple[Variant, ...]
    """The variants that had ended in one of the :data:`RETRIED` statuses."""
    bundle: Bundle
    """The demonstrations of :attr:`todo`, by SHA-256."""
    entries: dict[str, tuple]
    """Per hash of :attr:`todo`: its demonstrations' (text, sha256)."""
    plugins: dict[str, tuple[str, str]] = field(default_factory=dict)
    """Per hash of :attr:`todo` with a plug-in policy's file: its (entry, sha256)."""


def plan(variants: Iterable[Variant], runs_dir: Path, *, recordings: bool = False) -> Plan:
    """Compare the variants with what ``runs_dir`` holds (see the module's docstring);
    reads every demonstration file once, writes nothing. With ``recordings``, a variant
    done before without its recording runs again (said in :attr:`Plan.rerun`): its review
    files come from the run.

    Each demonstration file is also loaded once, as a run loads it, so that a file no run
    could read is refused here, before any run starts.

    Raises:
        InputError: a demonstration file is missing, unreadable or not a valid
            demonstration (the message names it), or a module entry names no module.
    """
    by_hash: dict[str, Variant] = {}
    for variant in variants:  # identical variants run once
        by_hash.setdefault(variant.hash, variant)
    files = _read_demonstrations(by_hash.values())
    demonstrations = {p for v in by_hash.values() for p in v.scenario.demonstration_paths()}
    for path in sorted(demonstrations):
        load_demonstration(path)
    digests = {path: digest for path, (digest, _) in files.items()}
    modules: dict[str, str] = {}
    inputs = {h: variant_inputs(v, digests, modules) for h, v in by_hash.items()}
    todo, done, rerun, retried = [], [], [], []
    for digest, variant in by_hash.items():
        run_dir = runs_dir / digest
        summary = read_summary(run_dir)
        if summary is None:
            todo.append(variant)
            continue
        changes = input_changes(_recorded_inputs(run_dir), inputs[digest])
        if changes:
            rerun.append((variant, "; ".join(changes)))
            todo.append(variant)
        elif summary.get("status", "ok") in RETRIED:
            retried.append(variant)
            todo.append(variant)
        elif (
            recordings
            and summary.get("status", "ok") in ("ok", "degraded")  # a run to record
            and not (run_dir / "recording.rrd").is_file()
        ):
            rerun.append((variant, "it has no recording, which --recordings asks for"))
            todo.append(variant)
        else:
            done.append(variant)
    plugins: dict[str, tuple[str, str]] = {}
    bundle, entries = _bundle(todo, files, plugins)
    return Plan(
        tuple(todo), tuple(done), inputs, tuple(rerun), tuple(retried), bundle, entries, plugins
    )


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
    say: Say | None = None,
    interrupts: tuple[type[BaseException], ...] = (KeyboardInterrupt,),
    task_function: TaskFunction | None = None,
) -> SweepReport:
    """Run the variants not yet done in ``out_dir`` with their current inputs, write each
    one's outputs, then the results table and figures (:mod:`wam_mic.sweeps.table`,
    :mod:`wam_mic.sweeps.figures`).

    ``progress``: ``None`` shows the bar on a terminal only; ``figures=False`` writes the
    tables alone (the frontier study's too, without its figure) and removes the figures an
    earlier call wrote into ``out_dir`` (see the module's docstring); ``say`` receives one
    line per variant that runs again because its inputs changed (and why), and one for
    those retried after an error. One of ``interrupts``
    raised during the runs (SIGINT's ``KeyboardInterrupt``; a caller's SIGTERM exception)
    stops the workers and returns with ``interrupted`` set, the finished variants kept and
    tabulated (no figures: an earlier call's are removed). ``task_function`` replaces
    :func:`wam_mic.sweeps.worker.run_task` in the workers (it must be importable by name
    there). ``say`` also receives one line per variant whose worker died while running it
    and that runs again.

    ``out_dir`` is locked for the whole call (:func:`wam_mic.storage.folder_lock`).

    Raises:
        InputError: bad backend options, a Ray cluster that could not be joined, an
            unreadable demonstration file, ``out_dir`` holding files wam_mic did not write,
            or another sweep or run writing ``out_dir`` now (nothing written then).
        StorageError: a write failed (disk full, permission).
    """
    check_backend(backend, workers, address)
    if backend == "local":
        check_main_importable()
    out_dir = Path(out_dir)
    with folder_lock(out_dir, "--out"):
        return _execute(
            sweep,
            variants,
            out_dir,
            backend=backend,
            workers=workers or default_workers(),
            address=address,
            recordings=recordings,
            rate=rate,
            progress=progress,
            figures=figures,
            say=say,
            interrupts=interrupts,
            task_function=task_function,
        )


def _execute(
    sweep: Sweep,
    variants: tuple[Variant, ...],
    out_dir: Path,
    *,
    backend: str,
    workers: int,
    address: str | None,
    recordings: bool,
    rate: float,
    progress: bool | None,
    figures: bool,
    say: Say | None,
    interrupts: tuple[type[BaseException], ...],
    task_function: TaskFunction | None,
) -> SweepReport:
    """:func:`execute`, ``out_dir`` locked."""
    from wam_mic.sweeps.figures import write_figures

    runs_dir = out_dir / "runs"
    planned = plan(variants, runs_dir, recordings=recordings)
    by_hash = {v.hash: v for v in planned.todo}
    tasks = [
        Task(
            v.hash,
            v.scenario.name,
            v.toml,
            planned.entries[v.hash],
            recordings,
            rate,
            plugin=planned.plugins.get(v.hash),
        )
        for v in planned.todo
    ]
    # Ray connects before the folder is claimed: a cluster that cannot be reached leaves
    # nothing written.
    ray_started = backend == "ray" and bool(tasks) and _ray_connect(workers, address)
    try:
        claim_folder(out_dir, "sweep")
    except BaseException:
        if ray_started:
            _ray_shutdown()
        raise
    tell = say or (lambda line: None)
    for variant, why in planned.rerun:
        tell(f"  variant {variant.index} ({variant.hash}) runs again: {why}")
    if planned.retried:
        retried = len(planned.retried)
        tell(f"  {retried} variant(s) that ended in error or were interrupted run again")

    def retrying(task: Task, how: str) -> None:
        index = by_hash[task.hash].index
        tell(f"  variant {index} ({task.hash}): its worker died ({how}); running it again")

    runner = (
        _ray(tasks, planned.bundle, task_function, shutdown=ray_started)
        if backend == "ray"
        else run_local(tasks, planned.bundle, workers, task_function, retrying)
    )
    ran = 0
    stopped_by: type[BaseException] | None = None
    returned: list[float] = []
    loops: list[float | None] = []
    started = time.perf_counter()
    # tqdm's disable=None: a bar on a terminal only.
    disable = None if progress is None else not progress
    bar = tqdm(total=len(tasks), desc=sweep.name, unit="run", disable=disable)
    try:
        with contextlib.closing(runner):
            for outcome in runner:
                returned.append(time.perf_counter() - started)
                variant = by_hash[outcome.hash]
                record(variant, outcome, runs_dir / outcome.hash, planned.inputs[variant.hash])
                loops.append(_loop_time(outcome))
                ran += 1
                bar.update(1)
    except interrupts as exc:
        stopped_by = type(exc)
    finally:
        bar.close()
    elapsed = time.perf_counter() - started
    rows = table.rows(sweep, variants, runs_dir, inputs=planned.inputs)
    # The table first: what was drawn from an earlier table goes only once it is written.
    written = list(table.write_table(rows, out_dir))
    if figures and stopped_by is None:
        written += write_figures(sweep, rows, out_dir / "figures")
    if sweep.study == "frontier" and stopped_by is None:
        from wam_mic.sweeps import frontier

        written += frontier.write_study(sweep, variants, rows, out_dir, figure=figures)
    drawn = set(_derived_names(written, out_dir))
    stale = [n for n in _listed_derived(out_dir) if n not in drawn and _is_file(out_dir / n)]
    statuses = Counter(row["status"] for row in rows)
    failures = tuple(
        (row["variant"], row["hash"], row["status"], row.get("error") or "")
        for row in rows
        if row["status"] != "ok"
    )
    report = SweepReport(
        out_dir=out_dir,
        variants=len(variants),
        skipped=len(planned.done),
        ran=ran,
        statuses=dict(statuses),
        failures=failures,
        interrupted=stopped_by is not None,
        elapsed_s=elapsed,
        backend=backend,
        workers=workers,
        files=tuple(written),
        removed=tuple(out_dir / name for name in stale),
        first_result_s=returned[0] if returned else None,
        last_result_s=returned[-1] if returned else None,
        rerun=tuple((v.index, v.hash, why) for v, why in planned.rerun),
        retried=len(planned.retried),
        stopped_by=stopped_by,
        hashes=tuple(v.hash for v in variants),
        steady_loop_s=None if None in loops[1:] else sum(t for t in loops[1:] if t is not None),
    )
    _write_report(sweep, report)
    return report


def _derived_names(files: Iterable[Path], out_dir: Path) -> list[str]:
    """The files among ``files`` that are drawn from the results table (figures, the
    frontier study's table: :data:`DERIVED_NAME`), relative to ``out_dir``, "/"-separated."""
    names = [p.relative_to(out_dir).as_posix() for p in files if p.is_relative_to(out_dir)]
    return [name for name in names if DERIVED_NAME.fullmatch(name)]


def _listed_derived(out_dir: Path) -> list[str]:
    """The files drawn from the table that ``out_dir/sweep.json`` lists (``"derived"``, and
    those a call stopped while it removed them left under ``"removing"``), only names of the
    form :data:`DERIVED_NAME`; none when it is missing, unreadable or lists none."""
    try:
        previous = json.loads((out_dir / "sweep.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return []
    if not isinstance(previous, dict):
        return []
    names = []
    for key in ("derived", "removing"):
        listed = previous.get(key)
        if isinstance(listed, list):
            names += [n for n in listed if isinstance(n, str) and DERIVED_NAME.fullmatch(n)]
    return list(dict.fromkeys(names))


def _is_file(path: Path) -> bool:
    """A file or a link (removing a link removes the link), not a folder."""
    return path.is_symlink() or path.is_file()


def _write_report(sweep: Sweep, report: SweepReport) -> None:
    """Write ``sweep.json`` and remove :attr:`SweepReport.removed`, in an order that an
    interruption at any point leaves true: ``"derived"`` names files that exist (written
    before it), and an earlier one still on disk stays named, under ``"removing"`` while it
    is removed, so that the next call removes it if this one did not.

    Raises:
        StorageError: a write or a removal failed.
    """
    path = report.out_dir / "sweep.json"
    facts = _report_json(sweep, report)
    if report.removed:
        removing = _derived_names(report.removed, report.out_dir)
        write_text(path, json.dumps({**facts, "removing": removing}, indent=2) + "\n")
        for stale in report.removed:
            try:
                stale.unlink(missing_ok=True)
            except OSError as exc:
                raise storage_error(exc, stale, "removing") from None
        with contextlib.suppress(OSError):
            os.rmdir(report.out_dir / "figures")  # only if that left it empty
    write_text(path, json.dumps(facts, indent=2) + "\n")


def _loop_time(outcome: Outcome) -> float | None:
    """The run's loop time [s] (its summary's ``wall_time_s``), ``None`` if it has none."""
    value = (outcome.summary or {}).get("wall_time_s")
    return float(value) if isinstance(value, int | float) and not isinstance(value, bool) else None


def record(
    variant: Variant, outcome: Outcome, run_dir: Path, inputs: dict[str, Any] | None = None
) -> None:
    """Write a variant's outputs into ``run_dir``, ``summary.json`` last; ``variant.json``
    records ``inputs`` (default: the variant's inputs now, its demonstrations read again).

    A previous run's ``summary.json`` is removed first, so that the folder never pairs a
    new ``variant.json`` with an old summary, and so are its review files that this outcome
    does not replace.

    Raises:
        StorageError: a write failed (the folder is then not done, and runs again).
    """
    if inputs is None:
        files = _read_demonstrations([variant])
        inputs = variant_inputs(variant, {path: digest for path, (digest, _) in files.items()})
    _remove_previous(run_dir, outcome)
    write_text(run_dir / "scenario.toml", variant.toml)
    for relative, data in outcome.files.items():
        write_bytes(run_dir / relative, data)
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
        "inputs": inputs,
    }
    write_text(run_dir / "variant.json", json.dumps(facts, indent=2) + "\n")
    from wam_mic.experiments.runner import summary_json

    write_text(run_dir / "summary.json", summary_json(summary))


def _remove_previous(run_dir: Path, outcome: Outcome) -> None:
    new = set(outcome.files)
    try:
        (run_dir / "summary.json").unlink(missing_ok=True)
        if "recording.rrd" not in new:
            (run_dir / "recording.rrd").unlink(missing_ok=True)
        figures = run_dir / "figures"
        if figures.is_dir() and not figures.is_symlink():
            for name in RUN_FIGURES.values():  # a file of another name is not wam_mic's
                if f"figures/{name}" not in new:
                    (figures / name).unlink(missing_ok=True)
            with contextlib.suppress(OSError):
                figures.rmdir()  # only if that left it empty
    except OSError as exc:
        raise storage_error(exc, run_dir, "clearing the previous run in") from None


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
    plugin = scenario.policy_file()
    if plugin is not None:  # the worker ran a copy of the plug-in's file too
        entry = scenario.policy.entry
        parameters = summary.get("parameters")
        if isinstance(parameters, dict) and isinstance(parameters.get("policy"), dict):
            summary["parameters"] = {**parameters, "policy": {**parameters["policy"]}}
            summary["parameters"]["policy"]["entry"] = entry
        facts = summary.get("policy_plugin")
        if isinstance(facts, dict):
            ran = str(facts.get("entry"))  # the copy's, which the status reasons name
            file = portable_path(plugin, scenario.base_dir)
            summary["policy_plugin"] = {**facts, "entry": entry, "file": file}
            reasons = summary.get("status_reasons")
            if isinstance(reasons, list):
                summary["status_reasons"] = [str(r).replace(ran, entry) for r in reasons]
    return summary


def _report_json(sweep: Sweep, report: SweepReport) -> dict[str, Any]:
    return {
        "sweep": sweep.name,
        "description": sweep.description,
        "base": portable_path(sweep.base, report.out_dir),
        "bases": {text: portable_path(path, report.out_dir) for text, path in sweep.bases},
        "mode": sweep.mode,
        "repeats": sweep.repeats,
        "axes": [{"name": a.name, "keys": list(a.keys), "values": a.size} for a in sweep.axes],
        "variants": report.variants,
        "skipped": report.skipped,
        "ran": report.ran,
        "rerun": [{"variant": i, "hash": h, "why": why} for i, h, why in report.rerun],
        "retried": report.retried,
        "statuses": report.statuses,
        "interrupted": report.interrupted,
        "backend": report.backend,
        "workers": report.workers,
        "wam_mic": wam_mic_version(),
        "elapsed_s": report.elapsed_s,
        "runs_per_minute": report.runs_per_minute,
        "steady_runs_per_minute": report.steady_runs_per_minute,
        "steady_loop_s": report.steady_loop_s,
        "loop_bound_runs_per_minute": report.loop_bound_runs_per_minute,
        "loop_bound_ratio": report.loop_bound_ratio,
        "derived": _derived_names(report.files, report.out_dir),
    }


def _failed(task: Task, exc: BaseException) -> Outcome:
    message = " ".join(f"{type(exc).__name__}: {exc}".split())
    return Outcome(task.hash, "error", 0.0, None, message)


@contextlib.contextmanager
def _connect_watchdog(address: str | None) -> Generator[None, None, None]:
    """While ``ray.init`` connects to the cluster at ``address``: SIGINT and SIGTERM at
    their default action (Ray's C++ holds the main thread, so Python's handlers would never
    run), and a daemon timer that ends the process with exit 2 and one line if the block has
    not left within :data:`RAY_CONNECT_TIMEOUT_S`. Nothing for a local instance (``None``)."""
    if address is None:
        yield
        return
    timeout = RAY_CONNECT_TIMEOUT_S

    def give_up() -> None:
        line = f"wam-mic: error: --address {address}: no Ray cluster answered within {timeout:g} s"
        with contextlib.suppress(Exception):
            print(line, file=sys.stderr, flush=True)
        os._exit(2)

    timer = threading.Timer(timeout, give_up)
    timer.daemon = True
    handlers: dict[int, Any] = {}
    if threading.current_thread() is threading.main_thread():
        for number in (signal.SIGINT, signal.SIGTERM):
            handlers[number] = signal.signal(number, signal.SIG_DFL)
    timer.start()
    try:
        yield
    finally:
        timer.cancel()
        for restored, handler in handlers.items():
            signal.signal(restored, handler)


def _ray_connect(workers: int, address: str | None) -> bool:
    """Start a local Ray instance of ``workers`` CPUs (``address`` ``None``) or connect to
    the cluster at ``address``, unless Ray is initialised already; return whether this call
    did (so that :func:`_ray_shutdown` is for the caller to call).

    Raises:
        InputError: Ray could not connect to the cluster at ``address`` (where no cluster
            answers at all, the process ends with exit 2: :func:`_connect_watchdog`).
    """
    # Read when Ray is imported or starts its processes. A local instance's node is
    # 127.0.0.1 and its servers listen on loopback only (Ray's single-machine mode, its
    # default on macOS and Windows); its workers run at the pool's priority, not Ray's
    # default nice 15, which halves their share of a machine that others also load.
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    if address is None:
        os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
        os.environ.setdefault("RAY_worker_niceness", "0")
    import ray

    if ray.is_initialized():
        return False
    options: dict[str, Any] = {"log_to_driver": False, "logging_level": "WARNING"}
    if address is None:
        options.update(num_cpus=workers, include_dashboard=False)
    try:
        with _connect_watchdog(address):
            ray.init(address=address, **options)
    except Exception as exc:
        if address is None:
            raise
        first = (str(exc).splitlines() or [""])[0][:300]
        raise InputError(
            f"--address {address}: Ray could not connect ({type(exc).__name__}: {first})"
        ) from None
    return True


def _ray_shutdown() -> None:
    import ray

    ray.shutdown()


def _ray(
    tasks: list[Task],
    bundle: Bundle,
    function: TaskFunction | None = None,
    *,
    shutdown: bool = False,
) -> Generator[Outcome, None, None]:
    """Run ``tasks`` as Ray tasks (one CPU each, run again once if their worker dies) on
    the Ray that :func:`_ray_connect` initialised; yield outcomes as they finish; shut Ray
    down at the end when ``shutdown``."""
    import ray

    remote = ray.remote(num_cpus=1, max_retries=1)(function or worker.run_task)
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
                except Exception as exc:  # the worker died twice, or Ray failed the task
                    yield _failed(submitted[ref], exc)
        finished = True
    finally:
        if not finished:
            for ref in pending:
                with contextlib.suppress(Exception):
                    ray.cancel(ref, force=True)
        if shutdown:
            ray.shutdown()
