"""The ``humanav`` command line.

Each area of the project owns one module in this package exposing
``register(sub: argparse._SubParsersAction) -> None`` (top-level subcommands) and optionally
``register_bench(sub) -> None`` (``humanav bench <name>`` subcommands). Handlers are set
with ``parser.set_defaults(func=callable)``; a handler returns an exit code.
Modules listed in ``AREAS`` that do not exist yet are skipped, so areas can land
independently.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence
from typing import Any

AREAS = [
    "services.cli.core",  # run, router, up, ps, health, settings
    "services.cli.maps_cli",  # paths, bench paths, map tools
    "services.cli.classifier_cli",  # train, eval, classify-track, bench infer, pedestrians
    "services.cli.bmap_cli",  # bmap build/show, route, bench bmap
    "services.cli.online_cli",  # bench loop, bench faults
    "services.cli.sim_cli",  # demo
    "services.cli.api_cli",  # bench api
    "services.cli.reliability_cli",  # bench fuzz, soak
    "services.cli.deploy_cli",  # compose, acl, secrets
]


class CLIError(Exception):
    """An error a user can act on: printed without a traceback, exit code 2."""


def load_map_arg(name: str) -> Any:
    """A map file or bundled map name given on the command line; a MapError becomes a CLIError."""
    from shared.maps.loading import load_map
    from shared.maps.model import MapError

    try:
        return load_map(name)
    except MapError as exc:
        raise CLIError(str(exc)) from exc


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="humanav",
        description="Humanising robot-assisted navigation: behavioural guidance for a robotic walker.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    bench = sub.add_parser("bench", help="benchmarks (JSON on stdout, last line)")
    bench_sub = bench.add_subparsers(dest="bench", metavar="BENCH")
    bench.set_defaults(func=lambda args: (bench.print_help(), 2)[1])
    for name in AREAS:
        try:
            mod = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:
                continue
            raise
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
    try:
        rc = func(args)
    except CLIError as exc:
        print(f"humanav: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # e.g. `humanav settings --markdown | head`
        sys.stderr.close()
        return 0
    return int(rc or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
