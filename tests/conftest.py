"""Shared fixtures."""

from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def repo_root() -> Path:
    """The repository's top level (where scenarios/ and assets/ live)."""
    return Path(__file__).resolve().parents[1]
