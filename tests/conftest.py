"""Shared fixtures. ``harness``: the plugin's ``humanav_harness`` (services/pytest_plugin.py, services.harness)."""

from __future__ import annotations

from pathlib import Path

import pytest

from services import pytest_plugin
from services.harness import Harness

REPO = Path(__file__).resolve().parents[1]
REFERENCE = REPO.parent / "shared"  # the read-only reference kit beside the repo


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """``integration`` (starts real processes) implies ``slow``: ``pytest -m "not slow"`` is the fast loop
    even for an integration test whose module forgot the second marker."""
    for item in items:
        if item.get_closest_marker("integration") and not item.get_closest_marker("slow"):
            item.add_marker(pytest.mark.slow)


def pytest_configure(config: pytest.Config) -> None:
    """The fixtures live in the package's pytest plugin (entry point ``pytest11: humanav``); registered here when
    the entry point is not loaded (a venv installed before it existed, ``PYTEST_DISABLE_PLUGIN_AUTOLOAD``)."""
    if not config.pluginmanager.is_registered(pytest_plugin):
        config.pluginmanager.register(pytest_plugin, "humanav")


@pytest.fixture
def harness(humanav_harness: Harness) -> Harness:
    """The plugin's ``humanav_harness``: a fresh router (loopback, free port), a client session, services via
    ``harness.start``; logs in ``<tmp_path>/humanav-logs``."""
    return humanav_harness


@pytest.fixture
def reference_dir() -> Path:
    if not REFERENCE.is_dir():
        pytest.skip("../shared reference kit not present")
    return REFERENCE


@pytest.fixture(scope="session")
def realtime_permitted() -> bool:
    """Whether this machine lets a process switch to SCHED_FIFO (tried in a thread of its own: the test process keeps
    its policy)."""
    import threading

    from shared.common.realtime import realtime

    out: list[str | None] = []
    t = threading.Thread(target=lambda: out.append(realtime(1, whole_process=False)))
    t.start()
    t.join(10)
    return out == [None]
