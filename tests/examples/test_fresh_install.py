"""A new user: a directory outside the repository, a fresh venv, ``pip install`` of the project, the README
example (docs/testing-against-the-bus.md = tests/examples/test_custom_driver.py) copied there, ``pytest``.

torch first, pinned (``torch==2.13.0``: the CPU build pip finds; any other spec would pull CUDA), then the
project from a copy of its tracked files (pip would otherwise write build/ and *.egg-info into the worktree)
with PyPI resolving its dependencies (pip's cache makes it ~2 min). Nothing of the repository's venv is used.
"""

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from tests.factories import REPO

pytestmark = [pytest.mark.slow]


def run(argv, cwd, env, timeout):
    out = subprocess.run(argv, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert out.returncode == 0, f"{' '.join(map(str, argv))} exited {out.returncode}:\n{out.stdout[-4000:]}\n{out.stderr[-4000:]}"
    return out


def copy_tracked(src: Path, dst: Path) -> None:
    files = subprocess.run(["git", "ls-files", "-z"], cwd=src, capture_output=True, check=True).stdout.split(b"\0")
    for f in filter(None, files):
        p = src / f.decode()
        if p.is_file():
            (dst / f.decode()).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(p, dst / f.decode())


def test_a_new_user_installs_the_project_and_the_readme_example_passes():
    with tempfile.TemporaryDirectory(prefix="humanav-new-user-") as tmp:
        root = Path(tmp)
        assert REPO not in root.parents
        env = {k: v for k, v in os.environ.items()
               if not k.startswith(("HUMANAV_", "PYTEST_", "VIRTUAL_ENV", "PYTHONPATH"))}  # fmt: skip
        env["PIP_DISABLE_PIP_VERSION_CHECK"] = "1"
        base = getattr(sys, "_base_executable", sys.executable)
        run([base, "-m", "venv", str(root / "venv")], root, env, 300)
        py = root / "venv" / "bin" / "python"
        run([py, "-m", "pip", "install", "-q", "torch==2.13.0"], root, env, 1200)
        copy_tracked(REPO, root / "src")
        run([py, "-m", "pip", "install", "-q", str(root / "src"), "pytest"], root, env, 1200)
        project = root / "my-walker"
        project.mkdir()
        shutil.copy(REPO / "tests" / "examples" / "test_custom_driver.py", project / "test_my_driver.py")
        out = run([py, "-m", "pytest", "-q", "-p", "no:cacheprovider"], project, env, 600)
        assert "2 passed" in out.stdout, out.stdout
        # the installed package, not the repository, ran the services
        where = run([py, "-c", "import services; print(services.__file__)"], project, env, 60).stdout
        assert str(root / "venv") in where, where
