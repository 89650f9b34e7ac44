"""Map / path commands: ``humanav paths``, ``humanav bench paths``, ``humanav bench prm``.

Library: :mod:`shared.planning.path_sets` (generation by protocol), :mod:`shared.planning.plot` (the PNG),
:mod:`shared.planning.bench` (the benchmarks).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from collections.abc import Iterator

from services.cli import CLIError, load_map_arg
from services.cli.profiling import add_profile_args, profiled


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "paths",
        help="generate synthetic human-like paths (PRM + G2 clothoids) into an .npz path set",
        description="Generate paths on a map: random start/goal pairs, or the paper's cross-intersection "
        "protocol (equal thirds left/right/straight). Uses every core (spawn process pool).",
    )
    p.add_argument("--map", required=True, help="map file, or a bundled map name (cross, povo2Atrium)")
    p.add_argument("--count", type=int, default=None, help="number of paths (default: paths.cross_paths for cross, else 100)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="output .npz path set")
    p.add_argument("--plot", default=None, help="also write a PNG of map, roadmap and paths")
    p.add_argument("--protocol", choices=("auto", "random", "cross"), default="auto",
                   help="auto = cross when the map is a cross, else random")
    p.add_argument("--rotations", default="0", help="cross protocol: comma-separated rotations in degrees (0,90,180,270)")
    p.add_argument("--workers", type=int, default=None, help="processes (default: every core)")
    p.set_defaults(func=cmd_paths)


def register_bench(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("paths", help="path generation throughput, collision-free fraction, curvature jumps")
    p.add_argument("--map", default="cross")
    p.add_argument("--count", type=int, default=1000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--protocol", choices=("auto", "random", "cross"), default="auto")
    p.add_argument("--rotations", default="0,90,180,270")
    p.add_argument("--workers", type=int, default=None, help="default: os.cpu_count()")
    p.add_argument("--json", action="store_true")
    add_profile_args(p, "the generation (the parent's share: it generates paths too; --workers 1 for all of it)")
    p.set_defaults(func=bench_paths)

    p = sub.add_parser("prm", help="roadmap build time and size on a map")
    p.add_argument("--map", required=True)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--repeat", type=int, default=3, help="builds to time (best is reported)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=bench_prm)


# ---------------------------------------------------------------------- helpers
def _rotations(text: str) -> tuple[int, ...]:
    try:
        rots = tuple(int(r) for r in text.split(",") if r.strip())
    except ValueError as exc:
        raise CLIError(f"--rotations must be comma-separated integers, got {text!r}") from exc
    if not rots or any(r % 90 for r in rots):
        raise CLIError(f"--rotations must be multiples of 90 degrees, got {text!r}")
    return rots


def _check_counts(count: int, workers: int | None) -> None:
    if count <= 0:
        raise CLIError(f"--count must be positive, got {count}")
    if workers is not None and workers < 1:
        raise CLIError(f"--workers must be ≥ 1, got {workers}")


@contextlib.contextmanager
def _planning_errors() -> Iterator[None]:
    from shared.planning.paths import PathError
    from shared.planning.prm import PRMError

    try:
        yield
    except (PathError, PRMError) as exc:
        raise CLIError(str(exc)) from exc


# ---------------------------------------------------------------------- commands
def cmd_paths(args: argparse.Namespace) -> int:
    from shared.planning.path_sets import generate_paths, resolve_protocol
    from shared.settings import get_settings

    fmap = load_map_arg(args.map)
    if fmap.import_report is not None:
        print(f"map {fmap.name}: {fmap.import_report.summary()}", file=sys.stderr)
    protocol = resolve_protocol(fmap, args.protocol)
    count = args.count if args.count is not None else (get_settings().paths.cross_paths if protocol == "cross" else 100)
    rotations = _rotations(args.rotations)
    _check_counts(count, args.workers)
    with _planning_errors():
        ps = generate_paths(fmap, protocol, count, args.seed, rotations, args.workers, progress=True)
    ps.save(args.out)
    st = ps.meta["stats"]
    print(
        f"{len(ps)} {protocol} paths on {fmap.name} → {args.out} "
        f"({st['seconds']:.2f} s, {st['workers']} workers, {st['dropped']} dropped attempts {st['reasons']})",
        file=sys.stderr,
    )
    if args.plot:
        from shared.planning.paths import get_prm
        from shared.planning.plot import plot_paths

        prm = get_prm(fmap, args.seed)
        plot_paths(fmap, ps, args.plot, prm=prm, title=f"{fmap.name}: {len(ps)} {protocol} paths (seed {args.seed})")
        print(f"plot → {args.plot}", file=sys.stderr)
    return 0


def _print_result(res: dict, as_json: bool, width: int) -> None:
    if as_json:
        print(json.dumps(res))
    else:
        for k, v in res.items():
            print(f"{k:{width}s} {v}")


def bench_paths(args: argparse.Namespace) -> int:
    from shared.planning import bench
    from shared.planning.path_sets import resolve_protocol

    fmap = load_map_arg(args.map)
    protocol = resolve_protocol(fmap, args.protocol)
    rotations = _rotations(args.rotations)
    _check_counts(args.count, args.workers or None)  # --workers 0 = every core, as the default
    with _planning_errors(), profiled(args):
        res = bench.bench_paths(fmap, protocol, args.count, args.seed, rotations, args.workers, progress=not args.json)
    _print_result(res, args.json, 28)
    return 0


def bench_prm(args: argparse.Namespace) -> int:
    from shared.planning import bench

    fmap = load_map_arg(args.map)
    with _planning_errors():
        res = bench.bench_prm(fmap, seed=args.seed, repeat=args.repeat)
    _print_result(res, args.json, 20)
    return 0
