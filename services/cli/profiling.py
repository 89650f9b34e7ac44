"""``--profile`` for benchmark commands: run the handler's work under :mod:`cProfile`.

:func:`add_profile_args` adds ``--profile [FILE]`` and ``--profile-top N`` to a parser;
``with profiled(args):`` around the measured work then profiles it when asked. The top functions
(by cumulative time) go to stderr, so a benchmark's JSON stays the last line of stdout; with a FILE
the raw statistics are also written there (``pstats`` format, e.g. for ``snakeviz``) and the same
top-N table to ``FILE.txt``. Only this process is profiled: work done in child processes (pool
workers, launched services) is not in it.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import sys
from collections.abc import Iterator
from pathlib import Path

from services.cli import CLIError

_STDERR = "-"


def add_profile_args(p: argparse.ArgumentParser, what: str = "the benchmark") -> None:
    p.add_argument("--profile", nargs="?", const=_STDERR, default=None, metavar="FILE",
                   help=f"profile {what} with cProfile (this process only): top functions to stderr; with FILE also the "
                        "raw stats to FILE (pstats) and the table to FILE.txt")  # fmt: skip
    p.add_argument("--profile-top", type=int, default=30, metavar="N", help="functions in the --profile table (default 30)")


def profile_table(prof: object, top: int) -> str:
    """The top ``top`` functions of a finished profile by cumulative time, then by own time."""
    import pstats

    buf = io.StringIO()
    st = pstats.Stats(prof, stream=buf)  # type: ignore[arg-type]
    st.strip_dirs().sort_stats("cumulative").print_stats(top)
    st.sort_stats("tottime").print_stats(top)
    return buf.getvalue()


@contextlib.contextmanager
def profiled(args: argparse.Namespace) -> Iterator[None]:
    """Profile the block when ``args.profile`` is set (see the module doc); otherwise do nothing."""
    target = getattr(args, "profile", None)
    if target is None:
        yield
        return
    top = int(getattr(args, "profile_top", 30))
    if top < 1:
        raise CLIError(f"--profile-top must be ≥ 1, got {top}")
    out = None if target == _STDERR else Path(target)
    if out is not None and not out.parent.is_dir():
        raise CLIError(f"--profile: directory {out.parent} does not exist")
    import cProfile

    prof = cProfile.Profile()
    prof.enable()
    try:
        yield
    finally:
        prof.disable()
        table = profile_table(prof, top)
        if out is not None:
            prof.dump_stats(str(out))
            out.with_name(out.name + ".txt").write_text(table)
        print(table, file=sys.stderr, flush=True)
        if out is not None:
            print(f"profile → {out} (pstats), {out}.txt", file=sys.stderr, flush=True)
