"""The local backend: a pool of worker processes that survives the death of any of them.

Each worker has a pipe of its own and runs :func:`wam_mic.sweeps.worker.serve`. The driver
sends a worker a task only when it is idle; the worker answers first with its process id,
which says that it has taken the task, then with the task's outcome. So the driver always
knows which task each worker is running, and a worker's death (its pipe closes: SIGKILL, a
crash, the kernel's out-of-memory killer) is charged to that task alone:

- the task it was running is run again, once, in the same sweep (:data:`ATTEMPTS` in all);
  if its worker dies again, it is returned as an ``"error"`` outcome saying so;
- a task it had been sent but not yet taken goes back to the queue, uncharged (up to
  :data:`LOST` times, so that workers that die as they start cannot loop forever);
- a new worker takes the dead one's place; the other workers, and the tasks they run or
  that wait in the queue, are not touched.

Workers start from Python's forkserver where the platform has one (see
:func:`pool_context`), else spawned; never forked from the driver (MuJoCo's OpenGL and
``fork`` from a process that may hold a context or threads do not mix). They ignore SIGINT
(a terminal sends it to every process of the group): the driver stops them when it stops,
with SIGTERM, which a worker turns into ``SystemExit`` so that its task's temporary files
are removed, then SIGKILL for one that has not ended within :data:`STOP_GRACE_S`.

The driver owns one temporary folder per pool (``wam_mic_sweep_XXXX`` in ``TMPDIR``), in
which each worker makes its task's folder for the copies of its demonstrations; the driver
removes it once the workers have ended, so a worker killed mid-task (SIGKILL) leaks nothing.
"""

from __future__ import annotations

import collections
import contextlib
import multiprocessing
import os
import shutil
import signal
import sys
import tempfile
import time
from collections.abc import Callable, Generator
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait
from multiprocessing.context import ForkServerContext, SpawnContext
from multiprocessing.process import BaseProcess

from wam_mic.errors import InputError, StorageError
from wam_mic.sweeps import worker
from wam_mic.sweeps.worker import Bundle, Outcome, Task, TaskFunction

ATTEMPTS = 2
"""Runs of a task whose worker died while running it: the first and one retry."""

LOST = 3
"""Workers a task may see die before they took it, before it is returned as an error."""

STOP_GRACE_S = 2.0
"""How long a stopped pool's workers have to end on SIGTERM before SIGKILL, [s]."""

PRELOAD = (
    "wam_mic.sweeps.worker",
    "wam_mic.experiments.runner",
    "wam_mic.control.impedance",
    "sklearn.mixture",
)
"""What the forkserver imports once, before it forks any worker: the run's Python layers
(NumPy, SciPy, the policies, the controller) with their compiled kernels loaded, and
scikit-learn's mixtures, which every GMM fit (the baseline a comparing scenario fits
too) imports and the GMM module imports only when it fits; none of MuJoCo, Pinocchio or
OpenGL, which a worker imports itself when its scenario needs them."""


def pool_context() -> ForkServerContext | SpawnContext:
    """How the pool starts its workers: ``forkserver`` where the platform has it (Linux,
    macOS), else ``spawn``.

    The forkserver is a fresh, single-threaded Python process, started once per driver
    process, that imports :data:`PRELOAD` and then forks each worker on request, so that a
    worker starts without importing wam_mic again. A worker forked from it holds no thread
    and no OpenGL context of the driver's. Its environment and ``sys.path`` are the
    server's, taken when the first pool of the process started it.
    """
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("spawn")
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(list(PRELOAD))
    return context


Retrying = Callable[[Task, str], None]
"""Told of each task whose worker died while running it and that runs again: the task and
how its worker ended ("killed by SIGKILL")."""


@dataclass
class _Worker:
    process: BaseProcess
    connection: Connection
    task: Task | None = None
    """The task sent to it, until its outcome comes back."""
    taken: bool = False
    """Whether it has said that it took :attr:`task`."""


def _death(process: BaseProcess) -> str:
    """How a worker process ended: "killed by SIGKILL", "exit code 1"."""
    process.join()
    code = process.exitcode
    if code is not None and code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit code {code}"


def check_main_importable() -> None:
    """Raise :class:`InputError` if a worker could not import the main module again, as
    the pool's start method has each worker do: a script read from standard input
    (``python - <<EOF``) names ``<stdin>``, no file. Its workers would each die with a
    traceback before they run anything."""
    main = sys.modules.get("__main__")
    path = getattr(main, "__file__", None)
    if path is not None and getattr(main, "__spec__", None) is None and not os.path.isfile(path):
        raise InputError(
            f"a local sweep's workers import the main script again, and {path!r} is no file "
            "(a script read from standard input): save the script to a file, its sweep under "
            "`if __name__ == '__main__':`"
        )


def run_local(
    tasks: list[Task],
    bundle: Bundle,
    workers: int,
    function: TaskFunction | None = None,
    retrying: Retrying | None = None,
) -> Generator[Outcome, None, None]:
    """Run ``tasks`` on ``workers`` processes; yield their outcomes as they finish.

    ``function`` (default :func:`wam_mic.sweeps.worker.run_task`) is what a worker calls for
    each task; it must be importable by name in a worker process. Each task travels with the
    demonstrations it names, through its worker's pipe. ``retrying`` is told of each task
    run again because its worker died running it. Closing the generator (or an exception in
    the driver, such as ``KeyboardInterrupt``) stops the workers.

    Raises:
        StorageError: the forkserver could not start (its socket's path under ``TMPDIR``
            too long), or the pool's temporary folder could not be made.
    """
    if not tasks:
        return
    context = pool_context()
    try:
        scratch = tempfile.mkdtemp(prefix="wam_mic_sweep_")
    except OSError as exc:
        where = tempfile.gettempdir()
        reason = exc.strerror or str(exc)
        raise StorageError(
            exc.errno or 0, f"{reason} making the sweep's temporary folder in {where} (TMPDIR)"
        ) from None
    queue = collections.deque(tasks)
    attempts: collections.Counter[str] = collections.Counter()
    lost: collections.Counter[str] = collections.Counter()
    pool: list[_Worker] = []

    def start() -> _Worker:
        mine, theirs = context.Pipe(duplex=True)
        process = context.Process(
            target=worker.serve,
            args=(theirs, function, scratch),
            name="wam_mic sweep",
            daemon=True,
        )
        try:
            process.start()
        except OSError as exc:
            if "AF_UNIX path too long" not in str(exc):
                raise
            theirs.close()
            mine.close()
            raise StorageError(
                exc.errno or 0,
                f"TMPDIR={tempfile.gettempdir()}: too long a path for the sweep's worker "
                "server's socket (AF_UNIX path too long); set TMPDIR to a shorter folder, "
                "such as /tmp",
            ) from None
        theirs.close()  # the worker holds its end: its death closes the pipe
        return _Worker(process, mine)

    def retire(dead: _Worker) -> None:
        dead.connection.close()
        pool.remove(dead)

    def died(dead: _Worker) -> Outcome | None:
        """Account for a dead worker's task; the error outcome once it has run out of
        attempts, else ``None`` (the task is queued again, first)."""
        how = _death(dead.process)
        task, taken = dead.task, dead.taken
        retire(dead)
        if task is None:
            return None
        counter = attempts if taken else lost
        counter[task.hash] += 1
        if taken and attempts[task.hash] >= ATTEMPTS:
            return Outcome(
                task.hash,
                "error",
                0.0,
                None,
                f"a worker process died while running this variant, {ATTEMPTS} times "
                f"(the last {how}); nothing else was charged for it",
            )
        if not taken and lost[task.hash] >= LOST:
            return Outcome(
                task.hash,
                "error",
                0.0,
                None,
                f"{LOST} worker processes died before they could run this variant (the last "
                f"{how}); a script that starts a sweep must do so under "
                "`if __name__ == '__main__':`",
            )
        if taken and retrying is not None:
            retrying(task, how)
        queue.appendleft(task)
        return None

    finished = False
    try:
        while queue or any(w.task is not None for w in pool):
            idle = [w for w in pool if w.task is None]
            while len(idle) < len(queue) and len(pool) < workers:
                pool.append(start())
                idle.append(pool[-1])
            for one in idle:
                if not queue:
                    break
                one.task = queue.popleft()
                needed = {sha: bundle[sha] for sha in one.task.digests()}
                try:
                    one.connection.send((one.task, needed))
                except OSError:  # it had died idle: the task goes back, as one not taken
                    failed = died(one)
                    if failed is not None:
                        yield failed
            busy = [w for w in pool if w.task is not None]
            if not busy:
                continue
            ready = set(wait([w.connection for w in busy] + [w.process.sentinel for w in busy]))
            for one in busy:
                if one.connection not in ready and one.process.sentinel not in ready:
                    continue
                outcome, alive = None, True
                try:
                    while outcome is None and one.connection.poll():
                        message = one.connection.recv()
                        if isinstance(message, Outcome):
                            outcome = message
                        else:
                            one.taken = True  # its process id: the task is taken
                except (EOFError, OSError):
                    alive = False
                if outcome is not None:
                    one.task, one.taken = None, False
                    yield outcome
                    if not one.process.is_alive():
                        died(one)  # it ended after its outcome: nothing to charge
                elif not alive or not one.process.is_alive():
                    failed = died(one)
                    if failed is not None:
                        yield failed
        finished = True
    finally:
        try:
            _stop(pool, finished=finished)
        finally:
            shutil.rmtree(scratch, ignore_errors=True)


def _stop(pool: list[_Worker], *, finished: bool) -> None:
    """End the workers: a finished pool's by closing their pipes (each then returns), a
    stopped one's by SIGTERM, then SIGKILL after :data:`STOP_GRACE_S`."""
    for one in pool:
        if not finished:
            with contextlib.suppress(Exception):
                one.process.terminate()
        with contextlib.suppress(Exception):
            one.connection.close()
    deadline = time.monotonic() + STOP_GRACE_S
    for one in pool:
        one.process.join(max(0.0, deadline - time.monotonic()))
        if one.process.is_alive():
            with contextlib.suppress(Exception):
                one.process.kill()
            one.process.join()
