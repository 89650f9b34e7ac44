"""Map / path commands: ``humanav paths``, ``humanav bench paths``, ``humanav bench prm``."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

from services.cli import CLIError, load_map_arg

_COLOURS = {0: "tab:blue", 1: "tab:red", 2: "tab:green"}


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


def _protocol(fmap: Any, protocol: str) -> str:
    from shared.planning.paths import PathError, cross_layout

    if protocol != "auto":
        return protocol
    try:
        cross_layout(fmap)
    except PathError:
        return "random"
    return "cross"


def _generate(fmap: Any, protocol: str, count: int, seed: int, rotations: tuple[int, ...],
              workers: int | None, progress: bool) -> Any:
    from shared.planning.paths import PathError, generate_cross_paths, generate_random_paths
    from shared.planning.prm import PRMError

    if count <= 0:
        raise CLIError(f"--count must be positive, got {count}")
    if workers is not None and workers < 1:
        raise CLIError(f"--workers must be ≥ 1, got {workers}")
    try:
        if protocol == "cross":
            return generate_cross_paths(fmap, count, seed, rotations=rotations, workers=workers, progress=progress)
        return generate_random_paths(fmap, count, seed, workers=workers, progress=progress)
    except (PathError, PRMError) as exc:
        raise CLIError(str(exc)) from exc


def plot_paths(fmap: Any, pathset: Any, out: str | Path, *, prm: Any = None, max_paths: int = 400,
               title: str | None = None) -> Path:
    """PNG of walls (grey), roadmap (light) and paths coloured by label (start ●, end ×)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    import shapely
    from matplotlib.collections import LineCollection
    from matplotlib.lines import Line2D

    from shared.behaviour.windows import CLASSES

    x0, y0, x1, y1 = fmap.bounds
    pad = 0.5
    frame = shapely.box(x0 - pad, y0 - pad, x1 + pad, y1 + pad)
    walls = frame.difference(fmap.free_space)
    w, h = x1 - x0 + 2 * pad, y1 - y0 + 2 * pad
    scale = 9.0 / max(w, h)
    fig, ax = plt.subplots(figsize=(max(4.0, w * scale), max(4.0, h * scale) + 0.4), dpi=130)
    for poly in shapely.get_parts(walls):
        if poly.is_empty:
            continue
        ax.fill(*poly.exterior.xy, color="0.55", lw=0)
        for r in poly.interiors:
            ax.fill(*r.xy, color="white", lw=0)
    if prm is not None:
        segs = prm.nodes[prm.edges]
        ax.add_collection(LineCollection(segs, colors="0.85", linewidths=0.3, zorder=1))
        ax.plot(prm.nodes[:, 0], prm.nodes[:, 1], ".", ms=1.0, color="0.7", zorder=1)
    n = len(pathset)
    idx = np.arange(n) if n <= max_paths else np.linspace(0, n - 1, max_paths).astype(int)
    cmap = plt.get_cmap("viridis")
    for k, i in enumerate(idx):
        sp = pathset.paths[i]
        lab = int(pathset.labels[i])
        col = _COLOURS.get(lab, cmap(k / max(1, len(idx) - 1)))
        ax.plot(sp.x, sp.y, "-", lw=0.8, color=col, alpha=0.8, zorder=2)
        ax.plot(sp.x[0], sp.y[0], "o", ms=2.5, color=col, zorder=3)
        ax.plot(sp.x[-1], sp.y[-1], "x", ms=3.5, color=col, zorder=3)
    labels_present = sorted(set(int(v) for v in pathset.labels[idx]))
    handles = [Line2D([], [], color=_COLOURS[c], label=CLASSES[c]) for c in labels_present if c in _COLOURS]
    if handles:
        ax.legend(handles=handles, loc="upper right", fontsize=7, framealpha=0.9)
    ax.set_aspect("equal")
    ax.set_xlim(x0 - pad, x1 + pad)
    ax.set_ylim(y0 - pad, y1 + pad)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title or f"{fmap.name}: {n} paths" + (f" ({len(idx)} shown)" if len(idx) < n else ""), fontsize=9)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out


# ---------------------------------------------------------------------- commands
def cmd_paths(args: argparse.Namespace) -> int:
    from shared.settings import get_settings

    fmap = load_map_arg(args.map)
    if fmap.import_report is not None:
        print(f"map {fmap.name}: {fmap.import_report.summary()}", file=sys.stderr)
    protocol = _protocol(fmap, args.protocol)
    count = args.count if args.count is not None else (get_settings().paths.cross_paths if protocol == "cross" else 100)
    ps = _generate(fmap, protocol, count, args.seed, _rotations(args.rotations), args.workers, progress=True)
    ps.save(args.out)
    st = ps.meta["stats"]
    print(
        f"{len(ps)} {protocol} paths on {fmap.name} → {args.out} "
        f"({st['seconds']:.2f} s, {st['workers']} workers, {st['dropped']} dropped attempts {st['reasons']})",
        file=sys.stderr,
    )
    if args.plot:
        from shared.planning.paths import get_prm

        prm = get_prm(fmap, args.seed)
        plot_paths(fmap, ps, args.plot, prm=prm, title=f"{fmap.name}: {len(ps)} {protocol} paths (seed {args.seed})")
        print(f"plot → {args.plot}", file=sys.stderr)
    return 0


def bench_paths(args: argparse.Namespace) -> int:
    from shared.planning.clothoid_spline import G2Spline  # noqa: F401 - import cost outside the timing

    fmap = load_map_arg(args.map)
    fmap.free_space  # noqa: B018 - geometry outside the timing (it is part of loading the map)
    protocol = _protocol(fmap, args.protocol)
    workers = args.workers or os.cpu_count() or 1
    t0 = time.perf_counter()
    ps = _generate(fmap, protocol, args.count, args.seed, _rotations(args.rotations), workers,
                   progress=not args.json)
    total = time.perf_counter() - t0
    st = ps.meta["stats"]
    ok = sum(bool(fmap.contains(sp.x, sp.y).all()) for sp in ps.paths)  # independent check
    max_jump = float(st["max_kappa_jump"])
    res = {
        "paths_per_s": round(len(ps) / total, 1),  # wall clock, everything included
        "cpu_ms_per_path": round(1e3 * st["cpu_s"] / max(1, len(ps)), 3),  # load-independent cost
        "collision_free_fraction": ok / max(1, len(ps)),
        "max_kappa_jump": max_jump,
        "workers": st["workers"],
        "dropped": st["dropped"],
        "reasons": st["reasons"],
        "paths": len(ps),
        "total_s": round(total, 3),
        "first_pool_result_s": round(st["startup_s"], 3),
        "protocol": protocol,
        "map": fmap.name,
        "cpu_count": os.cpu_count(),
    }
    if args.json:
        print(json.dumps(res))
    else:
        for k, v in res.items():
            print(f"{k:28s} {v}")
    return 0


def bench_prm(args: argparse.Namespace) -> int:
    from shared.planning.prm import PRM, PRMError

    fmap = load_map_arg(args.map)
    t_geom = time.perf_counter()
    fmap.free_space  # noqa: B018
    t_geom = time.perf_counter() - t_geom
    best = float("inf")
    prm = None
    from shared.planning import prm as prm_mod

    for _ in range(max(1, args.repeat)):
        prm_mod._CHECKERS.clear()  # time the inflation too
        t = time.perf_counter()
        try:
            prm = PRM.build(fmap, seed=args.seed)
        except PRMError as exc:
            raise CLIError(str(exc)) from exc
        best = min(best, time.perf_counter() - t)
    assert prm is not None
    res = {
        "build_s": round(best, 4),
        "nodes": int(len(prm.nodes)),
        "edges": int(len(prm.edges)),
        "components": int(prm.n_components),
        "largest_component": int(prm.component_sizes[0]),
        "free_area_m2": round(fmap.free_area, 2),
        "map_geometry_s": round(t_geom, 4),
        "map": fmap.name,
    }
    if args.json:
        print(json.dumps(res))
    else:
        for k, v in res.items():
            print(f"{k:20s} {v}")
    return 0
