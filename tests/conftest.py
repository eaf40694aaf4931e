"""Shared fixtures."""

import os
import sys
from pathlib import Path

# One BLAS/OpenMP thread in each test process and in what it starts: pytest-xdist already runs
# one worker per core, and a BLAS pool per worker of one thread per core oversubscribes the
# machine (OpenBLAS's idle threads spin). Numbers differ from a multi-threaded BLAS in the
# last bits only, which every cross-configuration comparison here allows for. Set before
# NumPy loads (here, in the workers); threadpoolctl catches a BLAS a plugin loaded earlier.
for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import pytest  # noqa: E402
from threadpoolctl import threadpool_limits  # noqa: E402

threadpool_limits(limits=1)

SLOWEST_FIRST = (
    "test_scenarios.py",
    "test_sweeps.py",
    "test_browser.py",
    "test_sweep_inputs.py",
    "test_full_disk.py",
    "test_frontier.py",
    "test_sweep_processes.py",
    "test_run_outputs.py",
    "test_recording.py",
    "test_counterfactuals.py",
    "test_packaging.py",
    "test_cli.py",
    "test_faults.py",
    "test_jit.py",
    "test_reuse.py",
    "test_figures.py",
    "test_docs.py",
)
"""Test files by decreasing wall time in the suite (the sum of each file's durations,
``pytest --durations=0``), each above 4 s; the others follow in their own order. Wall time,
not CPU time: a file that waits on its child processes holds its worker as long.
pytest-xdist hands whole files (``--dist loadfile``, its fixtures computed once) to
whichever worker is free, in this order: the longest first, so that none starts last and
keeps one core busy alone. An outdated order costs seconds, never a result."""


@pytest.fixture(autouse=True)
def _no_reuse_after():
    """A test that runs a sweep task in its own process (which turns reuse on, as a worker
    does) leaves the next test a process that keeps nothing."""
    yield
    from wam_mic import _reuse

    _reuse.disable()


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    rank = {name: i for i, name in enumerate(SLOWEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable: files whole


def _as_from_a_terminal(module: str, *args: str) -> list[str]:
    """The command line that runs ``python -m module args`` with SIGINT raising
    KeyboardInterrupt, as in a terminal, whatever this process's SIGINT disposition: a
    pytest started in the background ignores SIGINT, its children inherit that, and Python
    then installs no handler of its own (a test sending SIGINT would see it ignored)."""
    code = (
        "import runpy, signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
        f"sys.argv[0] = {module!r}; runpy.run_module({module!r}, run_name='__main__')"
    )
    return [sys.executable, "-c", code, *args]


@pytest.fixture(scope="session")
def terminal_command():
    """``terminal_command("wam_mic.cli", "run", ...)``: see :func:`_as_from_a_terminal`."""
    return _as_from_a_terminal


@pytest.fixture(scope="session")
def repo_root() -> Path:
    """The repository's top level (where scenarios/ and assets/ live)."""
    return Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def short_run():
    """Run a bundled scenario once per test session, optionally cut short or on the other
    plant: ``short_run("transport", duration=1.0)`` runs 1 s of the WAM transport;
    ``short_run("perturbation", plant="pointmass")`` the whole scenario on the unit mass.
    One cache for the whole session, shared with :func:`scenario_run`."""
    import dataclasses

    from wam_mic.experiments import load_scenario, run

    cache = {}

    def get(name: str, *, duration: float | None = None, plant: str | None = None):
        key = (name, duration, plant)
        if key not in cache:
            scenario = load_scenario(name)
            changes = {}
            if duration is not None:
                changes["duration"] = duration
            if plant is not None:
                changes["plant"] = dataclasses.replace(scenario.plant, kind=plant)
            cache[key] = run(dataclasses.replace(scenario, **changes))
        return cache[key]

    return get


@pytest.fixture(scope="session")
def scenario_run(short_run):
    """Run a bundled scenario, whole, once per test session: ``scenario_run("transport")``."""
    return lambda name: short_run(name)
