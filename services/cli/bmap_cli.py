"""Behavioural-map commands: ``humanav bmap build|show``, ``humanav route``, ``humanav bench bmap``
(library: :mod:`shared.bmap.build`, :mod:`shared.bmap.artefact`, :mod:`shared.bmap.route_reference`, :mod:`shared.bmap.bench`).

Regenerate the shipped behavioural maps (``models/bmaps/``) with::

    humanav bmap build --map cross --model default --out models/bmaps/cross.npz
    humanav bmap build --map povo2Atrium --model default --out models/bmaps/povo2Atrium.npz
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from services.cli import CLIError, load_map_arg


def register(sub: argparse._SubParsersAction) -> None:
    bmap = sub.add_parser("bmap", help="behavioural maps: build one for a map, or plot one")
    bsub = bmap.add_subparsers(dest="bmap_command", metavar="ACTION")
    bmap.set_defaults(func=lambda args: (bmap.print_help(), 2)[1])

    p = bsub.add_parser(
        "build",
        help="build a behavioural map (synthetic paths over the floor, classified, clustered per cell)",
        description="Generate synthetic paths in coverage rounds until every reachable cell has "
        "settings.bmap.min_samples_per_cell windows (or a cap), classify every window with the model and "
        "cluster each cell's windows into behaviour modes. Prints the coverage report.",
    )
    p.add_argument("--map", required=True, help="map file, or a bundled map name (cross, povo2Atrium)")
    p.add_argument("--model", default=None,
                   help="classifier name under models/ or a directory (default settings.classifier.model)")
    p.add_argument("--out", required=True, help="output .npz (e.g. models/bmaps/<map>.npz)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=None, help="processes for path generation (default: every core)")
    p.add_argument("--cell-m", type=float, default=None, help="cell size in metres (default settings.bmap.cell_m)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON (last line)")
    p.set_defaults(func=cmd_build)

    p = bsub.add_parser("show", help="plot a behavioural map (cells by dominant class, mode arrows) to a PNG")
    p.add_argument("file", help="behavioural map .npz")
    p.add_argument("--png", required=True, help="output PNG")
    p.add_argument("--map", default=None, help="the map it was built for (default: the map named in the file)")
    p.add_argument("--route", default=None, metavar="X,Y:X,Y", help="overlay the route reference from X,Y to X,Y (or X,Y:PLACE)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=cmd_show)

    p = sub.add_parser(
        "route",
        help="route reference: ideal path and per-cell references (class, heading, curvature, latent)",
        description="Plan the ideal path (PRM + G2 clothoid spline) and match it, cell by cell, to the "
        "behavioural map's modes.",
    )
    p.add_argument("--bmap", default=None, help="behavioural map .npz (default: the shipped one of --map)")
    p.add_argument("--map", default=None, help="map (default: the map named in the behavioural map)")
    p.add_argument("--from", dest="start", required=True, metavar="X,Y", help="start point")
    p.add_argument("--to", dest="goal", required=True, metavar="X,Y|PLACE", help="destination point or place name")
    p.add_argument("--theta0", type=float, default=None, help="initial heading (rad)")
    p.add_argument("--model", default=None, help="classifier (default: the one the behavioural map was built with)")
    p.add_argument("--geojson", default=None, help="also write the route as a GeoJSON Feature to this file")
    p.add_argument("--json", action="store_true", help="print the per-cell references as JSON")
    p.set_defaults(func=cmd_route)


def register_bench(bench_sub: argparse._SubParsersAction) -> None:
    p = bench_sub.add_parser("bmap", help="behavioural-map build time and coverage, route query latency")
    p.add_argument("--map", default="cross", help="map file or bundled name")
    p.add_argument("--model", default=None)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=None)
    p.add_argument("--queries", type=int, default=200, help="route queries to time (random free start/goal pairs)")
    p.add_argument("--out", default=None, help="also save the built behavioural map here")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=bench_bmap)


# ---------------------------------------------------------------------- helpers
def _load_model(name: str | None) -> Any:
    from shared.behaviour.classifier import ClassifierError, load_model

    try:
        return load_model(name)
    except ClassifierError as exc:
        raise CLIError(str(exc)) from exc


def _point(text: str, what: str) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise CLIError(f"{what} must be X,Y in metres (e.g. 1.5,10), got {text!r}") from None
    return x, y


def _goal(text: str) -> tuple[float, float] | str:
    if "," in text:
        return _point(text, "--to")
    return text


def _load_bmap(path: str | Path, fmap: Any = None) -> Any:
    from shared.bmap.artefact import BehaviouralMap, BehaviouralMapError

    try:
        return BehaviouralMap.load(path, fmap=fmap)
    except BehaviouralMapError as exc:
        raise CLIError(str(exc)) from exc


def _map_for(bm: Any, name: str | None) -> Any:
    if name is not None:
        return load_map_arg(name)
    src = bm.meta.get("map_source") or bm.map_name
    try:
        return load_map_arg(src)
    except CLIError as exc:
        raise CLIError(f"{exc}; pass --map with the map this behavioural map was built for") from None


def _check_map(bm: Any, fmap: Any) -> None:
    if fmap.content_hash() != bm.map_hash:
        raise CLIError(
            f"the behavioural map was built for map {bm.map_name!r} (hash {bm.map_hash[:12]}…), not for "
            f"{fmap.name!r} (hash {fmap.content_hash()[:12]}…); rebuild it with `humanav bmap build --map ...`"
        )


def _route(bm: Any, fmap: Any, start: tuple[float, float], goal: Any, model: Any = None, theta0: float | None = None) -> Any:
    from shared.bmap.artefact import BehaviouralMapError
    from shared.bmap.route_reference import RouteError, route_reference

    try:
        return route_reference(bm, fmap, start, goal, model=model, theta0=theta0)
    except RouteError as exc:
        raise CLIError(f"{exc} [{exc.kind}]") from exc
    except BehaviouralMapError as exc:
        raise CLIError(str(exc)) from exc


def _summary_line(bm: Any) -> str:
    c = bm.coverage
    return (
        f"{bm.map_name}: {c.get('valid_cells')} valid cells, {c.get('reachable_cells')} reachable, "
        f"{c.get('covered_cells')} covered (≥ {c.get('min_samples_per_cell')} windows, "
        f"{100 * c.get('covered_fraction', 0):.1f}%), {bm.n_modes} modes from {c.get('paths')} paths / "
        f"{c.get('windows')} windows"
    )


# ---------------------------------------------------------------------- commands
def cmd_build(args: argparse.Namespace) -> int:
    from shared.bmap.artefact import BehaviouralMapError
    from shared.bmap.build import build_behavioural_map

    fmap = load_map_arg(args.map)
    if fmap.import_report is not None:
        print(f"map {fmap.name}: {fmap.import_report.summary()}", file=sys.stderr)
    model = _load_model(args.model)
    t0 = time.perf_counter()
    try:
        bm = build_behavioural_map(
            fmap, model, seed=args.seed, workers=args.workers, progress=not args.json, cell_m=args.cell_m,
            map_source=args.map,
        )
    except BehaviouralMapError as exc:
        raise CLIError(str(exc)) from exc
    build_s = time.perf_counter() - t0
    out = bm.save(args.out)
    size = out.stat().st_size
    print(f"{_summary_line(bm)}; built in {build_s:.1f} s; wrote {out} ({size / 1024:.1f} KiB)", file=sys.stderr)
    if bm.coverage.get("uncovered"):
        print(f"uncovered cells (ix, iy): {bm.coverage['uncovered'][:20]}", file=sys.stderr)
    if args.json:
        s = bm.summary()
        s["coverage"] = {k: v for k, v in s["coverage"].items() if k != "rounds"}
        report = fmap.import_report.as_dict() if fmap.import_report is not None else None
        print(json.dumps({**s, "file": str(out), "bytes": size, "build_s": round(build_s, 3), "import_report": report}))
    return 0


def cmd_show(args: argparse.Namespace) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from shared.bmap.plot import plot_behavioural_map

    bm = _load_bmap(args.file)
    fmap = _map_for(bm, args.map)
    _check_map(bm, fmap)
    route = None
    if args.route:
        if ":" not in args.route:
            raise CLIError(f"--route must be X,Y:X,Y or X,Y:PLACE, got {args.route!r}")
        a, b = args.route.split(":", 1)
        route = _route(bm, fmap, _point(a, "--route start"), _goal(b))
    x0, y0, x1, y1 = fmap.bounds
    w = 9.0
    h = max(4.0, min(14.0, w * (y1 - y0) / max(x1 - x0, 1e-9)))
    fig, ax = plt.subplots(figsize=(w, h))
    plot_behavioural_map(bm, fmap, ax, route=route)
    fig.tight_layout()
    Path(args.png).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.png, dpi=120)
    plt.close(fig)
    print(f"{_summary_line(bm)}; wrote {args.png}", file=sys.stderr)
    if args.json:
        print(json.dumps({**bm.summary(), "png": args.png}))
    return 0


def cmd_route(args: argparse.Namespace) -> int:
    from shared.bmap.artefact import default_bmap_path

    if args.bmap is None:
        if args.map is None:
            raise CLIError("give --bmap FILE, or --map MAP to use the shipped behavioural map of a bundled map")
        path = default_bmap_path(args.map)
        if not path.is_file():
            raise CLIError(f"no shipped behavioural map {path}; "
                           f"build one with `humanav bmap build --map {args.map} --out {path}`")
    else:
        path = Path(args.bmap)
    bm = _load_bmap(path)
    fmap = _map_for(bm, args.map)
    _check_map(bm, fmap)
    model = _load_model(args.model) if args.model else None
    rr = _route(bm, fmap, _point(args.start, "--from"), _goal(args.goal), model, args.theta0)
    if args.geojson:
        Path(args.geojson).write_text(json.dumps(rr.to_geojson()) + "\n", encoding="utf-8")
    if args.json:
        print(json.dumps(rr.to_json()))
        return 0
    print(f"route {rr.start} -> {rr.goal_name or rr.goal}: {rr.path.length:.2f} m, {len(rr.route_cells)} cells "
          f"(+{len(rr.cells) - len(rr.route_cells)} near)")
    print(f"{'ix':>4} {'iy':>4} {'class':<9} {'θ* deg':>8} {'κ* 1/m':>8} {'support':>8} {'route θ':>8}")
    import math

    for c in rr.route_cells:
        print(f"{c.ix:4d} {c.iy:4d} {c.cls:<9} {math.degrees(c.theta):8.1f} {c.kappa:8.3f} {c.support:8.2f} "
              f"{math.degrees(c.route_theta):8.1f}{'' if c.matched else '  (no mode: route values)'}")
    return 0


def bench_bmap(args: argparse.Namespace) -> int:
    from shared.bmap.bench import bench_bmap as run_bench

    fmap = load_map_arg(args.map)
    model = _load_model(args.model)
    result = run_bench(fmap, model, model_name=args.model, seed=args.seed, workers=args.workers, queries=args.queries,
                       out=args.out, progress=not args.json, map_source=args.map)
    if args.json:
        print(json.dumps(result))
    else:
        for k, v in result.items():
            print(f"{k}: {v}")
    return 0
