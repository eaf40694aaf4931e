"""Shared fixtures."""

from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def repo_root() -> Path:
    """The repository's top level (where scenarios/ and assets/ live)."""
    return Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def scenario_run():
    """Run a bundled scenario once per test session: ``scenario_run("transport")``."""
    from wam_mic.experiments import load_scenario, run

    cache = {}

    def get(name: str):
        if name not in cache:
            cache[name] = run(load_scenario(name))
        return cache[name]

    return get
