"""The pytest plugin of humanav (entry point ``pytest11: humanav``): the pub/sub harness as fixtures.

Installed with the package, so a test in any project that has ``humanav`` installed can use:

- ``humanav_harness`` — a :class:`services.harness.Harness`: a fresh Zenoh router on a free loopback port and
  a client session, the services the test starts (real processes), torn down after the test whatever
  its outcome. Every process's output is kept in ``<tmp_path>/humanav-logs/<name>.log`` and its last lines
  are shown in the report of a failed test; a started service that exits during the test fails it
  (:class:`~services.harness.ServiceDied`, with its last log lines) at the next ``expect`` or at teardown.
- ``humanav_start`` — ``humanav_harness.start``: ``start("controller", settings={"controller.rate_hz": 50})``,
  ``start(MyService)``, ``start("motor-bridge", driver=MyDriver)``.
- ``humanav_bus`` — the typed client (the same harness): ``publish``, ``expect``, ``collect``, ``query``,
  ``replay`` and ``keys``.

docs/testing-against-the-bus.md shows a complete test.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from services.harness import Harness

_KEY = "_humanav_harness"


@pytest.fixture
def humanav_harness(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[Harness]:
    """A fresh router (127.0.0.1, free port) and a client session; services via ``.start``; logs kept per test."""
    env = {"HUMANAV_LOG_LEVEL": os.environ.get("HUMANAV_LOG_LEVEL", "INFO"), "HUMANAV_API__DATA_DIR": str(tmp_path / "data")}
    h = Harness(env=env, log_dir=tmp_path / "humanav-logs")
    setattr(request.node, _KEY, h)
    h.open()
    try:
        yield h
        if not _failed(request.node):
            h.check_services()  # a service that died after the test's last expect still fails it
    finally:
        h.final_logs = h.logs()  # type: ignore[attr-defined]
        h.close()


@pytest.fixture
def humanav_start(humanav_harness: Harness) -> Callable[..., Any]:
    """``start(*services, settings=None, env=None, driver=None, target=None, wait=True, timeout=60)``."""
    return humanav_harness.start


@pytest.fixture
def humanav_bus(humanav_harness: Harness) -> Harness:
    """The typed client of the test's router: publish, expect, collect, query, replay, keys."""
    return humanav_harness


def _failed(item: Any) -> bool:
    return any(getattr(item, f"_humanav_rep_{when}", None) is not None and getattr(item, f"_humanav_rep_{when}").failed
               for when in ("setup", "call"))  # fmt: skip


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]) -> Iterator[None]:
    """On a failure, the last log lines of every process the harness started, as a report section."""
    outcome = yield
    rep = outcome.get_result()
    setattr(item, f"_humanav_rep_{rep.when}", rep)
    h: Harness | None = getattr(item, _KEY, None)
    if h is None or not rep.failed:
        return
    text = h.logs() if h.stack.children else getattr(h, "final_logs", "")
    if text:
        where = f"; full logs in {h.log_dir}" if h.log_dir else ""
        rep.sections.append((f"humanav processes ({rep.when}: last lines{where})", text))
