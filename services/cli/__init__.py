"""The ``humanav`` command line.

Each area of the project owns one module in this package exposing
``register(sub: argparse._SubParsersAction) -> None`` (top-level subcommands) and optionally
``register_bench(sub) -> None`` (``humanav bench <name>`` subcommands). Handlers are set
with ``parser.set_defaults(func=callable)``; a handler returns an exit code.
The areas are listed in :func:`areas` (their order is the order of ``humanav --help``).
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from collections.abc import Sequence
from types import ModuleType
from typing import Any


class CLIError(Exception):
    """An error a user can act on: printed without a traceback, exit code 2 (as is a
    :class:`shared.settings.SettingsError`, one line per bad field)."""


class Terminated(BaseException):  # noqa: N818 - like KeyboardInterrupt, not an error: nothing catches it by accident
    """SIGTERM arrived: raised in the main thread so that every ``finally`` runs — a command that started processes
    (``humanav demo``'s stack, a benchmark's services, each in a session of its own) stops them on the way out
    instead of leaving them running. Commands with their own SIGTERM handling (``up``, ``record``, a service) set
    theirs over this one. Exit code 143."""


def _terminate(_signum: int, _frame: Any) -> None:
    raise Terminated()


def load_map_arg(name: str) -> Any:
    """A map file or bundled map name given on the command line; a MapError becomes a CLIError."""
    from shared.maps.loading import load_map
    from shared.maps.model import MapError

    try:
        return load_map(name)
    except MapError as exc:
        raise CLIError(str(exc)) from exc


def areas() -> tuple[ModuleType, ...]:
    """The CLI area modules (imported here, not at the top: each imports CLIError from this package)."""
    from services.cli import (
        api_cli,  # bench api
        assess_cli,  # assess, tracks import
        bmap_cli,  # bmap build/show, route, bench bmap
        classifier_cli,  # train, eval, classify-track, bench infer, pedestrians
        core,  # run, router, up, ps, health, settings
        deploy_cli,  # compose, acl, secrets
        maps_cli,  # paths, bench paths, bench prm
        online_cli,  # bench loop, bench faults
        record_cli,  # record, replay, bench record / record-loop / replay
        reliability_cli,  # bench fuzz, soak
        sim_cli,  # demo
    )

    return (core, maps_cli, classifier_cli, bmap_cli, assess_cli, online_cli, sim_cli, api_cli, reliability_cli, record_cli,
            deploy_cli)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="humanav",
        description="Humanising robot-assisted navigation: behavioural guidance for a robotic walker.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    bench = sub.add_parser("bench", help="benchmarks (JSON on stdout, last line)")
    bench_sub = bench.add_subparsers(dest="bench", metavar="BENCH")
    bench.set_defaults(func=lambda args: (bench.print_help(), 2)[1])
    for mod in areas():
        mod.register(sub)
        if hasattr(mod, "register_bench"):
            mod.register_bench(bench_sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    func = getattr(args, "func", None)
    if func is None:
        parser.print_help()
        return 2
    from shared.settings import SettingsError

    ours = threading.current_thread() is threading.main_thread() and signal.getsignal(signal.SIGTERM) is signal.SIG_DFL
    if ours:
        signal.signal(signal.SIGTERM, _terminate)
    try:
        rc = func(args)
    except Terminated:
        return 143
    except CLIError as exc:
        print(f"humanav: error: {exc}", file=sys.stderr)
        return 2
    except SettingsError as exc:  # one line per bad field, wherever the settings were first read
        for line in exc.problems:
            print(f"humanav: error: {line}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # e.g. `humanav settings --markdown | head`
        sys.stderr.close()
        return 0
    finally:  # a SIGTERM once the command is done ends the process as usual, not with a Terminated traceback (1)
        if ours:
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
    return int(rc or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
