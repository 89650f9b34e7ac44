"""Atomic, durable file writes and ``.npz`` archives.

Every writer here does the same five steps, so a reader (or a machine that loses power) sees either
the old file or the whole new one, never a part:

1. write to a temporary name in the target's directory (or in ``tmp_dir``, which must be on the
   same filesystem), created exclusively (``O_EXCL``) with the requested permission bits;
2. flush and ``fsync`` the temporary file;
3. ``os.replace`` it onto the target (atomic on POSIX);
4. ``fsync`` the target's directory, so the rename itself is on disk;
5. on any failure before the rename, remove the temporary file and re-raise: the old file is untouched.

Directory fsync is best effort (some filesystems refuse it with ``EINVAL``); file fsync is not.
:func:`atomic_path` hands a temporary *path* to writers that want a file name.
:func:`publish_dir` does the same for a whole directory built under a temporary name.
:func:`load_npz` reads an archive written by :func:`save_npz_atomic` (no pickles) and raises
:class:`NpzError` with the path and the reason instead of numpy's or zipfile's own exceptions.
"""

from __future__ import annotations

import contextlib
import os
import secrets
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

import numpy as np

__all__ = [
    "NpzError",
    "atomic_open",
    "atomic_path",
    "atomic_write",
    "atomic_write_text",
    "fsync_dir",
    "load_npz",
    "publish_dir",
    "save_npz_atomic",
]


class NpzError(ValueError):
    """An ``.npz`` archive is missing or cannot be read; the message names the file and the reason."""

    def __init__(self, path: str | Path, reason: str) -> None:
        self.path = Path(path)
        self.reason = reason
        super().__init__(f"{path}: {reason}")


def fsync_dir(path: str | Path) -> None:
    """fsync a directory (makes a rename or a new entry in it durable); best effort."""
    with contextlib.suppress(OSError):
        fd = os.open(str(path), os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _tmp_name(path: Path, tmp_dir: Path | None) -> Path:
    parent = tmp_dir if tmp_dir is not None else path.parent
    return parent / f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp"


@contextlib.contextmanager
def atomic_open(path: str | Path, *, tmp_dir: str | Path | None = None, mode: int | None = None) -> Iterator[IO[bytes]]:
    """A binary file to write; on a clean exit it replaces ``path`` atomically and durably.

    ``mode``: permission bits of the new file (e.g. ``0o600`` for secrets; set on the temporary file
    before any byte is written). Default: ``0o666`` minus the umask, like :func:`open`.
    """
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tdir = Path(tmp_dir) if tmp_dir is not None else None
    if tdir is not None:
        tdir.mkdir(parents=True, exist_ok=True)
    tmp = _tmp_name(p, tdir)
    fd = os.open(str(tmp), os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0),
                 0o666 if mode is None else mode)  # fmt: skip
    try:
        if mode is not None:
            os.fchmod(fd, mode)  # exact bits, whatever the umask
        with os.fdopen(fd, "wb") as f:
            fd = -1  # owned by f now
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, p)
    except BaseException:
        if fd >= 0:
            os.close(fd)
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    fsync_dir(p.parent)


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """A temporary path to hand to a writer that wants a file name (``torch.save``, ``savefig``).

    The path is ``<name>.tmp`` inside a private temporary directory beside ``path`` (so a writer that
    derives something from the name, as ``torch.save`` derives its archive name, sees the same name
    every time). On a clean exit the file is fsynced and replaces ``path`` atomically, and the
    directory is fsynced; on failure nothing of it is left.
    """
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    work = p.parent / f".{p.name}.{os.getpid()}.{secrets.token_hex(4)}.d"
    work.mkdir()
    tmp = work / f"{p.name}.tmp"
    try:
        yield tmp
        if not tmp.is_file():
            raise FileNotFoundError(f"the writer did not create {tmp}")
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.replace(tmp, p)
    finally:
        with contextlib.suppress(OSError):
            tmp.unlink()
        with contextlib.suppress(OSError):
            work.rmdir()
    fsync_dir(p.parent)


def atomic_write(path: str | Path, data: bytes, *, tmp_dir: str | Path | None = None, mode: int | None = None) -> Path:
    """Write ``data`` to ``path``: afterwards ``path`` holds either its old content or all of ``data``."""
    with atomic_open(path, tmp_dir=tmp_dir, mode=mode) as f:
        f.write(data)
    return Path(path)


def atomic_write_text(
    path: str | Path, text: str, *, encoding: str = "utf-8", tmp_dir: str | Path | None = None, mode: int | None = None
) -> Path:
    """:func:`atomic_write` of ``text`` encoded with ``encoding``."""
    return atomic_write(path, text.encode(encoding), tmp_dir=tmp_dir, mode=mode)


def save_npz_atomic(path: str | Path, /, **arrays: Any) -> Path:
    """``np.savez_compressed(path, **arrays)``, atomically and durably; the name is used as given
    (no ``.npz`` is appended). Returns the path."""
    with atomic_open(path) as f:
        np.savez_compressed(f, **arrays)
    return Path(path)


def load_npz(path: str | Path) -> dict[str, np.ndarray]:
    """Every array of an ``.npz`` archive (pickled objects refused), read fully into memory.

    Raises :class:`NpzError` when the file is missing, is not an npz archive, is truncated or
    corrupted, or holds pickled objects.
    """
    p = Path(path)
    if not p.is_file():
        raise NpzError(p, "no such file")
    try:
        with open(p, "rb") as f:
            head = f.read(4)
    except OSError as exc:
        raise NpzError(p, f"cannot read ({exc.strerror or exc})") from None
    if head not in (b"PK\x03\x04", b"PK\x05\x06"):
        raise NpzError(p, f"not an .npz archive (it starts with {head!r}, a zip archive starts with b'PK')")
    try:
        with np.load(p, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except OSError as exc:
        raise NpzError(p, f"cannot read ({exc.strerror or exc})") from None
    except Exception as exc:  # noqa: BLE001 - zipfile, zlib and numpy raise many types for bad bytes
        raise NpzError(p, f"not a readable .npz archive (truncated or corrupted? {type(exc).__name__}: {exc})") from None


def publish_dir(src: str | Path, dst: str | Path) -> Path:
    """Make a directory built under a temporary name (``src``) appear whole at ``dst``.

    fsyncs every file and directory under ``src``, renames it to ``dst`` (which must not exist or be
    empty) and fsyncs ``dst``'s parent. Returns ``dst``.
    """
    s, d = Path(src), Path(dst)
    for p in sorted(s.rglob("*")):
        if p.is_file() and not p.is_symlink():
            with open(p, "rb") as f:
                os.fsync(f.fileno())
    for p in sorted((q for q in s.rglob("*") if q.is_dir()), reverse=True):
        fsync_dir(p)
    fsync_dir(s)
    d.parent.mkdir(parents=True, exist_ok=True)
    os.replace(s, d)
    fsync_dir(d.parent)
    return d
