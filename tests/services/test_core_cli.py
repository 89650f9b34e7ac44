"""``humanav`` commands on bad settings: one line per bad field on stderr, exit 2, no traceback, nothing
started (``humanav up`` checks before it starts the router)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from services.cli.core import _selected


def run(*args: str, **env: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "services.cli", *args], capture_output=True, text=True, timeout=120,
                          env={**os.environ, **env})  # fmt: skip


@pytest.mark.parametrize("argv", [("up", "--for", "1", "--port", "1"), ("settings",), ("run", "controller"),
                                  ("record", "--dir", "/nonexistent/x"), ("demo", "--in-process")])  # fmt: skip
def test_a_settings_typo_is_one_line_and_exit_2(argv):
    out = run(*argv, HUMANAV_CONTROLLER__A0="abc", HUMANAV_CONTROLER__B0="1")
    assert out.returncode == 2, out.stderr[-2000:]
    lines = [ln for ln in out.stderr.splitlines() if ln.strip()]
    assert "Traceback" not in out.stderr
    assert any(ln.startswith("humanav: error: controller.a0: ") and "HUMANAV_CONTROLLER__A0='abc'" in ln for ln in lines), lines
    assert any(ln.startswith("humanav: error: HUMANAV_CONTROLER__B0: unknown settings section") for ln in lines), lines


def test_up_starts_the_recorder_only_when_asked_and_first():
    assert "recorder" not in _selected(None)
    names = _selected(None, record=True)
    assert names[0] == "recorder" and names[1:] == _selected(None)
    assert _selected("controller,recorder") == ["recorder", "controller"]
