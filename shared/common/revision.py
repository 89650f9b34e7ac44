"""The git revision of a checkout, read from its files (no ``git`` process: a service must never fork
once its bus session is open).

Handles a normal ``.git`` directory and a worktree (``.git`` is a file ``gitdir: …``), loose and packed
refs. ``HUMANAV_GIT_REVISION`` overrides (an image built without ``.git``); "unknown" when neither says.
"""

from __future__ import annotations

import os
from pathlib import Path


def _git_dir(root: Path) -> Path | None:
    dot = root / ".git"
    if dot.is_dir():
        return dot
    if dot.is_file():
        text = dot.read_text(encoding="utf-8", errors="replace").strip()
        if text.startswith("gitdir:"):
            p = Path(text.split(":", 1)[1].strip())
            return p if p.is_absolute() else (root / p).resolve()
    return None


def _resolve_ref(git_dir: Path, ref: str) -> str | None:
    common = git_dir
    cd = git_dir / "commondir"
    if cd.is_file():  # a worktree: refs live in the main repository
        c = Path(cd.read_text(encoding="utf-8").strip())
        common = c if c.is_absolute() else (git_dir / c).resolve()
    for base in (git_dir, common):
        f = base / ref
        if f.is_file():
            return f.read_text(encoding="utf-8").strip()
    packed = common / "packed-refs"
    if packed.is_file():
        for line in packed.read_text(encoding="utf-8", errors="replace").splitlines():
            parts = line.split()
            if len(parts) == 2 and parts[1] == ref:
                return parts[0]
    return None


def git_revision(root: str | Path) -> str:
    """The commit checked out at ``root`` (40 hex digits), ``HUMANAV_GIT_REVISION``, or "unknown"."""
    env = os.environ.get("HUMANAV_GIT_REVISION")
    if env:
        return env
    try:
        git_dir = _git_dir(Path(root))
        if git_dir is None:
            return "unknown"
        head = (git_dir / "HEAD").read_text(encoding="utf-8").strip()
        if head.startswith("ref:"):
            return _resolve_ref(git_dir, head.split(":", 1)[1].strip()) or "unknown"
        return head or "unknown"
    except OSError:
        return "unknown"
