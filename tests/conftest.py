"""Shared fixtures."""

from pathlib import Path

import pytest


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
