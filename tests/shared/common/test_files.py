"""Atomic, durable writes and npz archives (shared/common/files.py)."""

from __future__ import annotations

import os
import stat
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from shared.common import files
from shared.common.files import (
    NpzError,
    atomic_open,
    atomic_path,
    atomic_write,
    atomic_write_text,
    load_npz,
    publish_dir,
    save_npz_atomic,
)


@pytest.fixture
def fsyncs(monkeypatch: pytest.MonkeyPatch) -> list[Path]:
    """The paths every os.fsync in shared.common.files was called on, in order."""
    seen: list[Path] = []
    real = os.fsync

    def spy(fd: int) -> None:
        seen.append(Path(os.readlink(f"/proc/self/fd/{fd}")))
        real(fd)

    monkeypatch.setattr(files.os, "fsync", spy)
    return seen


def leftovers(d: Path, keep: set[str]) -> list[str]:
    return sorted(p.name for p in d.iterdir() if p.name not in keep)


def test_content_lands_whole_and_file_and_directory_are_fsynced(tmp_path: Path, fsyncs: list[Path]) -> None:
    p = tmp_path / "sub" / "a.bin"
    assert atomic_write(p, b"old") == p  # parent directories are created
    atomic_write(p, b"new content")
    assert p.read_bytes() == b"new content"
    assert leftovers(p.parent, {"a.bin"}) == []
    # per write: the temporary file (which became p), then the directory
    assert fsyncs[-1] == p.parent and fsyncs[-2].parent == p.parent and fsyncs[-2].name.startswith(".a.bin.")
    atomic_write_text(tmp_path / "t.txt", "héllo\n")
    assert (tmp_path / "t.txt").read_text(encoding="utf-8") == "héllo\n"


def test_tmp_dir_and_mode(tmp_path: Path) -> None:
    tmp_dir = tmp_path / "tmp"
    p = atomic_write(tmp_path / "secret.env", b"K=V\n", tmp_dir=tmp_dir, mode=0o600)
    assert p.read_bytes() == b"K=V\n" and stat.S_IMODE(p.stat().st_mode) == 0o600
    assert leftovers(tmp_dir, set()) == []
    old_umask = os.umask(0o077)
    try:
        atomic_write(tmp_path / "public.txt", b"x", mode=0o644)  # exact bits whatever the umask
    finally:
        os.umask(old_umask)
    assert stat.S_IMODE((tmp_path / "public.txt").stat().st_mode) == 0o644


def test_a_failure_mid_write_leaves_the_old_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    p = tmp_path / "a.json"
    atomic_write(p, b'{"v": 1}')
    with pytest.raises(RuntimeError, match="disk on fire"):
        with atomic_open(p) as f:
            f.write(b'{"v": 2, "half')
            raise RuntimeError("disk on fire")
    assert p.read_bytes() == b'{"v": 1}' and leftovers(tmp_path, {"a.json"}) == []

    def no_space(fd: int) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(files.os, "fsync", no_space)  # the data never reached the disk: no rename
    with pytest.raises(OSError, match="No space left"):
        atomic_write(p, b'{"v": 3}')
    assert p.read_bytes() == b'{"v": 1}' and leftovers(tmp_path, {"a.json"}) == []
    monkeypatch.undo()
    with pytest.raises(ValueError, match="cannot be an array"):
        _failing_npz(p)  # fails after the first array is in the archive
    assert p.read_bytes() == b'{"v": 1}' and leftovers(tmp_path, {"a.json"}) == []


def _failing_npz(p: Path) -> None:
    class Boom:
        def __array__(self, *a: Any, **k: Any) -> np.ndarray:
            raise ValueError("cannot be an array")

    save_npz_atomic(p, ok=np.zeros(3), boom=Boom())


def test_npz_round_trip(tmp_path: Path, fsyncs: list[Path]) -> None:
    arrays = {"x": np.arange(10, dtype=np.float32), "m": np.eye(3, dtype=np.int8), "s": np.frombuffer(b"{}", np.uint8)}
    p = save_npz_atomic(tmp_path / "data.bin", **arrays)  # the name is used as given
    assert p == tmp_path / "data.bin" and leftovers(tmp_path, {"data.bin"}) == []
    assert fsyncs[-1] == tmp_path
    back = load_npz(p)
    assert set(back) == set(arrays)
    for k, v in arrays.items():
        assert back[k].dtype == v.dtype and np.array_equal(back[k], v)
    with np.load(p) as z:  # a plain, compressed npz any numpy reads
        assert z["x"].tolist() == list(range(10))


@pytest.mark.parametrize(
    ("content", "reason"),
    [
        (None, "no such file"),
        (b"", "not an .npz archive"),
        (b"hello, not numpy", "not an .npz archive \\(it starts with b'hell'"),
        ("npy", "not an .npz archive"),
        ("truncated", "not a readable .npz archive \\(truncated or corrupted"),
        ("pickled", "not a readable .npz archive.*(pickle|Object arrays)"),
    ],
)
def test_bad_file_gives_a_clear_error(tmp_path: Path, content: Any, reason: str) -> None:
    p = tmp_path / "bad.npz"
    if content == "npy":
        np.save(tmp_path / "bad.npy", np.zeros(3))
        (tmp_path / "bad.npy").rename(p)
    elif content == "truncated":
        save_npz_atomic(p, x=np.arange(1000.0))
        p.write_bytes(p.read_bytes()[:200])
    elif content == "pickled":
        np.savez(p, o=np.array([{"a": 1}], dtype=object))
    elif content is not None:
        p.write_bytes(content)
    with pytest.raises(NpzError, match=reason) as info:
        load_npz(p)
    assert str(info.value).startswith(f"{p}: ") and info.value.path == p
    assert isinstance(info.value, ValueError)


def test_atomic_path_for_writers_that_want_a_file_name(tmp_path: Path, fsyncs: list[Path]) -> None:
    target = tmp_path / "weights.pt"
    with atomic_path(target) as tmp:
        assert tmp.name == "weights.pt.tmp" and tmp.parent.parent == tmp_path and not target.exists()
        tmp.write_bytes(b"w1")
    assert target.read_bytes() == b"w1" and leftovers(tmp_path, {"weights.pt"}) == []
    assert fsyncs[-1] == tmp_path and fsyncs[-2].name == "weights.pt.tmp"
    with pytest.raises(KeyError):
        with atomic_path(target) as tmp:
            tmp.write_bytes(b"half")
            raise KeyError("writer failed")
    assert target.read_bytes() == b"w1" and leftovers(tmp_path, {"weights.pt"}) == []
    with pytest.raises(FileNotFoundError, match="did not create"):
        with atomic_path(target):
            pass
    assert target.read_bytes() == b"w1" and leftovers(tmp_path, {"weights.pt"}) == []


def test_publish_dir_moves_a_whole_tree_after_fsyncing_it(tmp_path: Path, fsyncs: list[Path]) -> None:
    part = tmp_path / "tmp" / "job-1"
    (part / "sub").mkdir(parents=True)
    (part / "a.npz").write_bytes(b"A")
    (part / "sub" / "b.json").write_bytes(b"B")
    final = publish_dir(part, tmp_path / "artefacts" / "bmap-1")
    assert (final / "a.npz").read_bytes() == b"A" and (final / "sub" / "b.json").read_bytes() == b"B"
    assert not part.exists()
    synced = {p.name for p in fsyncs}
    assert {"a.npz", "b.json", "sub", "job-1"} <= synced  # files, then directories, under their old names
    assert fsyncs[-1] == tmp_path / "artefacts"


def test_common_imports_nothing_from_shared() -> None:
    from tests.factories import module_imports

    for p in sorted((Path(files.__file__).parent).glob("*.py")):
        assert module_imports(f"shared.common.{p.stem}" if p.stem != "__init__" else "shared.common") == set(), p.name
