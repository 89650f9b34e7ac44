"""CLI of the behaviour classifier: train, eval, classify-track, bench infer, bench pedestrians.

The pipelines live in the library: :mod:`shared.behaviour.pipeline` (train, eval),
:mod:`shared.behaviour.tracks` (track files, classify-track), :mod:`shared.behaviour.bench` (bench infer),
:mod:`shared.behaviour.pedestrians` (bench pedestrians).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import time
from collections.abc import Iterator
from typing import Any

from services.cli import CLIError


# ---------------------------------------------------------------------------- helpers
def _settings() -> Any:
    from shared.settings import get_settings

    return get_settings()


def _progress_enabled(args: argparse.Namespace) -> bool:
    return not getattr(args, "json", False) and sys.stderr.isatty()


@contextlib.contextmanager
def _user_errors(*kinds: type[Exception]) -> Iterator[None]:
    """These library errors (their messages name what to fix) become CLIError: exit 2, no traceback."""
    try:
        yield
    except kinds as exc:
        raise CLIError(str(exc)) from exc


def _load_classifier(name: str | None, threads: int | None = None) -> Any:
    from shared.behaviour.classifier import ClassifierError, load_model

    with _user_errors(ClassifierError):
        return load_model(name, threads=threads if threads is not None else _settings().classifier.torch_threads)


def _print_json(obj: Any) -> None:
    print(json.dumps(obj, allow_nan=True))


# ---------------------------------------------------------------------------- train
def _cmd_train(args: argparse.Namespace) -> int:
    from shared.behaviour.pipeline import PipelineError, train_model
    from shared.maps.model import MapError
    from shared.planning.paths import PathError

    with _user_errors(MapError, PathError, PipelineError):
        res = train_model(
            map_name=args.map, protocol=args.protocol, labels=args.labels, out=args.out, seed=args.seed, paths=args.paths,
            rotation=args.rotation, epochs=args.epochs, workers=args.workers, progress=_progress_enabled(args),
            use_cache=not args.no_cache, log=sys.stderr,
        )
    sec = res["seconds"]
    print(f"training took {sec['total']:.1f} s (network training {sec['train']:.1f} s, paths {sec['paths']:.1f} s; "
          f"{sec['cpu_main_process']:.1f} s CPU in the main process)",
          file=sys.stdout if not args.json else sys.stderr)
    if args.json:
        _print_json(res)
    return 0


# ---------------------------------------------------------------------------- eval
def _cmd_eval(args: argparse.Namespace) -> int:
    from shared.behaviour.classifier import ClassifierError
    from shared.behaviour.pipeline import PipelineError, eval_model
    from shared.maps.model import MapError
    from shared.planning.paths import PathError

    with _user_errors(ClassifierError, PipelineError, MapError, PathError):
        res = eval_model(args.model, args.map, args.seed, args.paths, args.labels, args.rotation, args.workers,
                         _progress_enabled(args), sys.stderr)
    if not args.json:
        a = res["accuracy"]
        print(f"model {res['model']} on {res['paths']} fresh {res['map']} paths (seed {res['seed']}), "
              f"labels {res['label_protocol']}:")
        print("  accuracy  " + "  ".join(f"{k} {v:.4f}" for k, v in a.items()))
        print("  rmse      " + "  ".join(f"{k} {v:.4f}" for k, v in res["rmse"].items()))
        print(f"  confusion (rows true L/R/S, cols predicted) {res['confusion']}")
        print(f"  windows {res['windows']} scored {res['scored_windows']} ambiguous {res['ambiguous_windows']}")
    head = {k: res[k] for k in ("accuracy", "rmse", "confusion", "label_protocol")}
    rest = {k: v for k, v in res.items() if k not in head}
    if args.json:
        _print_json({**head, **rest})
    return 0


# ---------------------------------------------------------------------------- classify-track
def _cmd_classify_track(args: argparse.Namespace) -> int:
    from shared.behaviour.tracks import TrackError, classify_track, read_track_csv

    with _user_errors(TrackError):  # validate every file before any work
        tracks = [(f, read_track_csv(f, min_points=0)) for f in args.files]
    clf = _load_classifier(args.model)
    results = {f: classify_track(clf, *trk) for f, trk in tracks}
    if args.json:
        _print_json(results[args.files[0]] if len(args.files) == 1 else results)
        return 0
    from shared.behaviour.windows import CLASSES

    for f, entries in results.items():
        print(f"{f}: {len(entries)} windows")
        for e in entries:
            probs = (e["p_left"], e["p_right"], e["p_straight"])
            k = max(range(3), key=lambda i: probs[i])
            print(f"  t {e['t']:9.3f}  s {e['s']:8.2f}  x {e['x']:8.3f}  y {e['y']:8.3f}  {CLASSES[k]:8s} "
                  f"L {probs[0]:.3f} R {probs[1]:.3f} S {probs[2]:.3f}")
    return 0


# ---------------------------------------------------------------------------- benches
def _cmd_bench_infer(args: argparse.Namespace) -> int:
    from shared.behaviour.bench import bench_infer
    from shared.behaviour.classifier import ClassifierError

    with _user_errors(ClassifierError):
        res = bench_infer(args.model, args.singles, args.batch, args.threads, args.batch_threads)
    if not args.json:
        print(f"single window: p50 {res['single_us_p50']:.1f} µs, p99 {res['single_us_p99']:.1f} µs (numpy path; torch "
              f"p50 {res['single_torch_us_p50']:.1f} µs); batch: {res['batch_windows_per_s']:.0f} windows/s")
    else:
        _print_json(res)
    return 0


def _cmd_bench_pedestrians(args: argparse.Namespace) -> int:
    from shared.behaviour.pedestrians import PedestrianDataError, evaluate_all

    clf = _load_classifier(args.model)
    t0 = time.perf_counter()
    with _user_errors(PedestrianDataError):
        res = evaluate_all(clf, args.root, progress=_progress_enabled(args))
    res["seconds"] = time.perf_counter() - t0
    res["model"] = clf.meta.get("name")
    if not args.json:
        print("| dataset | windows | scored | agreement | raw L/R/S/ambiguous | predicted L/R/S |")
        print("|---|---|---|---|---|---|")
        for name, r in res["datasets"].items():
            rc, pc = r["raw_counts"], r["pred_counts"]
            print(f"| {name} | {r['windows']} | {r['scored']} | {r['agreement']:.3f} | "
                  f"{rc['left']}/{rc['right']}/{rc['straight']}/{rc['ambiguous']} | "
                  f"{pc['left']}/{pc['right']}/{pc['straight']} |")
        o = res["overall"]
        print(f"| **all** | {o['windows']} | {o['scored']} | {o['agreement']:.3f} | | |")
    else:
        _print_json(res)
    return 0


# ---------------------------------------------------------------------------- registration
def _cmd_calibrate(args: argparse.Namespace) -> int:
    from shared.behaviour.classifier import ClassifierError
    from shared.behaviour.pipeline import PipelineError, calibrate_model
    from shared.maps.model import MapError
    from shared.planning.paths import PathError

    with _user_errors(ClassifierError, PipelineError, MapError, PathError):
        rep = calibrate_model(args.model, fit=args.fit, seed=args.seed, paths=args.paths, eval_paths=args.eval_paths,
                              write=args.write, workers=args.workers)  # fmt: skip
    if args.json:
        _print_json(rep)
        return 0
    print(f"temperature {rep['temperature']} (fit: {rep['fit']}; previous {rep['previous_temperature']})")
    for k, s in rep["sets"].items():
        print(f"  {k:22s} windows {s['windows']:6d} (ambiguous {s['ambiguous_windows']:5d})  ECE {s['ece_raw']} → "
              f"{s['ece_calibrated']}{'  [fitted on]' if s['fitted_on'] else ''}")
    for k, why in rep["missing"].items():
        print(f"  {k}: not scored ({why})")
    if rep.get("written"):
        print(f"wrote {rep['written']}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help="train the behaviour classifier (Net1 autoencoder + Net2) on cross-map paths")
    p.add_argument("--map", default="cross", help="map name or file (default: cross)")
    p.add_argument("--protocol", choices=("default", "paper"), default="default",
                   help="default: tuned (≈1 min); paper: Adam 1e-3, batch 64, 300+300 epochs, frozen encoder")
    p.add_argument("--labels", choices=("geometric", "paper"), default=None,
                   help="window label protocol (default: settings.windows.label_protocol)")
    p.add_argument("--out", required=True, help="output directory, e.g. models/NAME")
    p.add_argument("--seed", type=int, default=None, help="training seed (default settings.classifier.seed)")
    p.add_argument("--paths", type=int, default=None, help="cross paths to generate (default settings.classifier.train_paths)")
    p.add_argument("--rotation", choices=("none", "random"), default=None,
                   help="rotation augmentation (default settings.classifier.rotation)")
    p.add_argument("--epochs", type=int, default=None, help="override the Net1 (and, for --protocol paper, Net2) epoch count")
    p.add_argument("--workers", type=int, default=None, help="path-generation processes (default: all cores)")
    p.add_argument("--no-cache", action="store_true", help="regenerate paths and do not write data/cache/")
    p.add_argument("--json", action="store_true", help="print a JSON summary as the last line")
    p.set_defaults(func=_cmd_train)

    p = sub.add_parser("eval", help="evaluate a model on a fresh set of cross-map paths")
    p.add_argument("--model", default=None, help="model name under models/ or a directory (default settings.classifier.model)")
    p.add_argument("--map", default="cross")
    p.add_argument("--seed", type=int, default=1, help="test-set seed (eval namespace, disjoint from training seeds)")
    p.add_argument("--paths", type=int, default=600)
    p.add_argument("--labels", choices=("geometric", "paper"), default=None,
                   help="label protocol to score (default: the model's)")
    p.add_argument("--rotation", choices=("none", "random"), default="none", help="rotate every test path by a random angle")
    p.add_argument("--workers", type=int, default=None)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_cmd_eval)

    p = sub.add_parser("calibrate", help="expected calibration error on held-out windows (ambiguous band included); "
                       "temperature scaling")
    p.add_argument("--model", default=None)
    p.add_argument("--fit", default="synthetic+pedestrians",
                   choices=("synthetic", "pedestrians", "synthetic+pedestrians", "none"),
                   help="windows the temperature is fitted on (default: synthetic calibration paths and ETH/UCY, equal weight)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--paths", type=int, default=300, help="synthetic calibration paths (calib seed namespace)")
    p.add_argument("--eval-paths", type=int, default=600, help="synthetic evaluation paths (eval seed namespace)")
    p.add_argument("--write", action="store_true", help="store the temperature and the report in the model's metadata.json")
    p.add_argument("--workers", type=int, default=None)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_cmd_calibrate)

    p = sub.add_parser("classify-track", help="classify CSV tracks (header t,x,y) through live reconstruction")
    p.add_argument("files", nargs="+", metavar="FILE.csv")
    p.add_argument("--model", default=None)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_cmd_classify_track)


def register_bench(bench_sub: argparse._SubParsersAction) -> None:
    p = bench_sub.add_parser("infer", help="classifier latency (single window) and throughput (batch)")
    p.add_argument("--model", default=None)
    p.add_argument("--singles", type=int, default=5000)
    p.add_argument("--batch", type=int, default=200_000)
    p.add_argument("--threads", type=int, default=None, help="torch threads (default settings.classifier.torch_threads)")
    p.add_argument("--batch-threads", type=int, default=None, help="torch threads for the batch part (default: --threads)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_cmd_bench_infer)

    p = bench_sub.add_parser("pedestrians", help="agreement with raw-track geometric labels on ETH/UCY tracks")
    p.add_argument("--model", default=None)
    p.add_argument("--root", default=None, help="directory of ETH/UCY .txt files (default ../shared/data/pedestrians/eth_ucy)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_cmd_bench_pedestrians)
