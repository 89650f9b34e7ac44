"""Shared fixtures. ``harness``: a router on a free loopback port + helpers (services.harness)."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest

from services.harness import Harness

REPO = Path(__file__).resolve().parents[1]
REFERENCE = REPO.parent / "shared"  # the read-only reference kit beside the repo


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """``integration`` (starts real processes) implies ``slow``: ``pytest -m "not slow"`` is the fast loop
    even for an integration test whose module forgot the second marker."""
    for item in items:
        if item.get_closest_marker("integration") and not item.get_closest_marker("slow"):
            item.add_marker(pytest.mark.slow)


@pytest.fixture
def harness(tmp_path: Path) -> Iterator[Harness]:
    """A fresh router (loopback, free port) and a client session; services via ``harness.start``."""
    env = {"HUMANAV_LOG_LEVEL": os.environ.get("HUMANAV_LOG_LEVEL", "INFO"), "HUMANAV_API__DATA_DIR": str(tmp_path / "data")}
    h = Harness(env=env, log_dir=tmp_path / "logs")
    with h:
        yield h


@pytest.fixture
def reference_dir() -> Path:
    if not REFERENCE.is_dir():
        pytest.skip("../shared reference kit not present")
    return REFERENCE
