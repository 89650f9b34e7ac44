"""The ``humanav`` entry point (services/cli/__init__.py): SIGTERM to a command that started processes stops them."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from tests.factories import REPO, wait_until


def _children(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                if int((d / "stat").read_text().rsplit(")", 1)[1].split()[1]) == pid:
                    out.append(int(d.name))
            except (OSError, IndexError, ValueError):
                continue
    return out


def _running(pid: int) -> bool:
    try:
        return (Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]) not in ("Z", "X")
    except OSError:
        return False


@pytest.mark.integration
def test_sigterm_to_a_demo_stops_the_stack_it_started(tmp_path) -> None:
    """The stack's services run in sessions of their own (Ctrl-C reaches only the demo, which stops them in order):
    a plain SIGTERM to the demo used to end it at once and leave the router and the services running."""
    p = subprocess.Popen([sys.executable, "-m", "services.cli", "demo", "--map", "cross", "--profiles", "diligent",
                          "--controllers", "baseline", "--no-api", "--no-plots", "--out", str(tmp_path / "demo")],
                         cwd=REPO, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                         env={**os.environ, "PYTHONUNBUFFERED": "1"})  # fmt: skip
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(ln.decode(errors="replace") for ln in p.stderr), daemon=True)
    reader.start()
    kids: list[int] = []
    try:
        assert wait_until(lambda: any("stack up" in ln for ln in lines), timeout=120), "".join(lines)[-2000:]
        # the router and the classifier, then the run's own: the motor bridge, the localiser, the controller …
        assert wait_until(lambda: len(_children(p.pid)) >= 4, timeout=60), "".join(lines)[-2000:]
        kids = _children(p.pid)
        p.send_signal(signal.SIGTERM)
        assert p.wait(60) == 143, "".join(lines)[-3000:]
        assert wait_until(lambda: not any(_running(k) for k in kids), timeout=30), [k for k in kids if _running(k)]
    finally:
        if p.poll() is None:
            p.kill()
        for k in kids:  # (a demo that died without stopping them leaves them to init: not its children any more)
            if _running(k):
                os.kill(k, signal.SIGKILL)
