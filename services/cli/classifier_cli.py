"""CLI of the behaviour classifier: train, eval, classify-track, bench infer, bench pedestrians."""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

from services.cli import CLIError, load_map_arg

TRAIN_NS, EVAL_NS = "train", "eval"


# ---------------------------------------------------------------------------- helpers
def _settings() -> Any:
    from shared.settings import get_settings

    return get_settings()


def _progress_enabled(args: argparse.Namespace) -> bool:
    return not getattr(args, "json", False) and sys.stderr.isatty()


def _load_classifier(name: str | None, threads: int | None = None) -> Any:
    from shared.behaviour.classifier import ClassifierError, load_model

    try:
        return load_model(name, threads=threads if threads is not None else _settings().classifier.torch_threads)
    except ClassifierError as exc:
        raise CLIError(str(exc)) from exc


def _cache_dir() -> Path:
    from shared.settings import REPO_ROOT

    return REPO_ROOT / "data" / "cache" / "classifier"


def _generator_fingerprint() -> str:
    """Hash of the path-generator sources and settings, so cached path sets go stale when they change."""
    from shared.settings import REPO_ROOT

    h = hashlib.sha256()
    for rel in ("shared/planning/paths.py", "shared/planning/prm.py", "shared/planning/clothoid_spline.py"):
        p = REPO_ROOT / rel
        if p.is_file():
            h.update(p.read_bytes())
    s = _settings()
    h.update(json.dumps({"paths": s.paths.model_dump(), "prm": s.prm.model_dump()}, sort_keys=True).encode())
    return h.hexdigest()[:16]


def cross_paths(fmap: Any, count: int, seed: int, workers: int | None, progress: bool, use_cache: bool = True) -> Any:
    """Cross-protocol paths, cached under data/cache/ (keyed by map hash, count, seed, generator)."""
    from shared.planning.paths import generate_cross_paths
    from shared.planning.sampling import PathSet, PathSetError

    key = hashlib.sha256(f"{fmap.content_hash()}|{count}|{seed}|{_generator_fingerprint()}".encode()).hexdigest()[:20]
    path = _cache_dir() / f"paths-{key}.npz"
    if use_cache and path.is_file():
        try:
            return PathSet.load(path)
        except PathSetError:
            pass
    try:
        ps = generate_cross_paths(fmap, count, seed, workers=workers, progress=progress)
    except ValueError as exc:
        raise CLIError(f"cannot generate cross paths on map {fmap.name!r}: {exc}") from exc
    if use_cache:
        ps.save(path)
    return ps


def _print_json(obj: Any) -> None:
    print(json.dumps(obj, allow_nan=True))


# ---------------------------------------------------------------------------- train
def train_model(
    *,
    map_name: str = "cross",
    protocol: str = "default",
    labels: str | None = None,
    out: str | Path,
    seed: int | None = None,
    paths: int | None = None,
    rotation: str | None = None,
    epochs: int | None = None,
    workers: int | None = None,
    progress: bool = False,
    use_cache: bool = True,
    log: Any = None,
) -> dict[str, Any]:
    """The whole `humanav train`: paths → dataset → Net1/Net2 → test metrics → models/NAME."""
    import numpy as np
    import torch

    from shared.behaviour.classifier import Classifier, derive_seed, evaluate, save_model
    from shared.behaviour.dataset import TEST, DatasetConfig, build_dataset
    from shared.behaviour.nets import NetConfig, parameter_count
    from shared.behaviour.training import TrainConfig, train

    def say(msg: str) -> None:
        if log is not None:
            print(msg, file=log, flush=True)

    s = _settings()
    seed = s.classifier.seed if seed is None else int(seed)
    labels = labels or s.windows.label_protocol
    rotation = rotation or s.classifier.rotation
    count = paths or s.classifier.train_paths
    t0 = time.perf_counter()
    c0 = time.process_time()
    fmap = load_map_arg(map_name)
    path_seed = derive_seed(TRAIN_NS, seed)
    ps = cross_paths(fmap, count, path_seed, workers, progress, use_cache)
    t_paths = time.perf_counter() - t0
    say(f"paths: {len(ps)} cross-protocol paths on {fmap.name!r} (seed {path_seed}) in {t_paths:.1f} s")

    dcfg = DatasetConfig.from_settings(
        label_protocol=labels, split_seed=seed, rotation=rotation, rotation_copies=s.classifier.rotation_copies, rotation_seed=seed
    )
    t1 = time.perf_counter()
    ds = build_dataset(ps, dcfg, map_hash=fmap.content_hash())
    ds_path = _cache_dir() / f"dataset-{ds.dataset_hash[:20]}.npz"
    if use_cache and not ds_path.is_file():
        ds.save(ds_path)
    t_ds = time.perf_counter() - t1
    summ = ds.summary()
    say(f"dataset: {summ['windows']} windows, hash {ds.dataset_hash[:12]} ({t_ds:.1f} s); train {summ['train']}")

    if protocol == "paper":
        tcfg = TrainConfig.paper(seed=seed, threads=s.classifier.train_threads, epochs=epochs or s.classifier.epochs_paper)
        ncfg = NetConfig(n=dcfg.n, latent=s.classifier.latent, linear_shortcut=False)
    elif protocol == "default":
        over = {"net1_epochs": epochs} if epochs else {}
        tcfg = TrainConfig(seed=seed, threads=s.classifier.train_threads, **over)
        ncfg = NetConfig(n=dcfg.n, latent=s.classifier.latent)
    else:
        raise CLIError(f"unknown training protocol {protocol!r} (default | paper)")

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=tcfg.net1_epochs + tcfg.net2_epochs + tcfg.finetune_epochs, unit="epoch", file=sys.stderr)

    def prog(stage: str, e: int, n: int, m: dict[str, float]) -> None:
        if bar is not None:
            bar.set_description(stage)
            bar.set_postfix({k: f"{v:.4g}" for k, v in m.items()})
            bar.update(1)

    t2 = time.perf_counter()
    net, rep = train(ds, ncfg, tcfg, progress=prog)
    if bar is not None:
        bar.close()
    t_train = time.perf_counter() - t2

    clf = Classifier(net, {"label_protocol": labels, "ds_m": s.windows.ds_m})
    te = ds.indices(TEST, labelled=False)
    torch.set_num_threads(max(1, s.classifier.train_threads))
    test = evaluate(clf, ds.windows[te], ds.labels[te])
    total = time.perf_counter() - t0
    cpu = time.process_time() - c0  # this process only (path-generation workers not included)
    meta = {
        "name": Path(out).name,
        "ds_m": s.windows.ds_m,
        "label_protocol": labels,
        "thresholds": {"turn_threshold_rad": dcfg.turn_threshold_rad, "straight_threshold_rad": dcfg.straight_threshold_rad},
        "map": fmap.name,
        "map_hash": fmap.content_hash(),
        "training_set_hash": ds.dataset_hash,
        "dataset_config": dcfg.to_json(),
        "dataset_summary": summ,
        "train_config": tcfg.to_json(),
        "train_seeds": {
            "seed": seed,
            "path_seed_namespace": TRAIN_NS,
            "path_seeds": [path_seed],
            "split_seed": dcfg.split_seed,
            "rotation_seed": dcfg.rotation_seed,
            "torch_seed": tcfg.seed,
        },
        "paths_meta": {k: v for k, v in ps.meta.items() if k in ("generator", "protocol", "seed", "count", "map_name", "map_hash", "stats")},
        "parameters": parameter_count(net),
        "metrics": {
            "test_heldout_paths": test,
            "val_accuracy_average": rep["val_acc"],
            "net1_val_loss": rep["net1_val_loss"],
            "net1_pca_val_loss": rep.get("net1_pca_val_loss"),
            "net2_frozen_val_accuracy": rep["net2_frozen_val_acc"],
            "net1_best_epoch": rep["net1_best_epoch"],
            "net1_epochs_run": len(rep["net1"]),
        },
        "timing_s": {"paths": t_paths, "dataset": t_ds, "train": t_train, "total": total,
                     "net1": rep["net1_s"], "net2": rep["net2_s"], "finetune": rep["finetune_s"], "cpu_main_process": cpu},
        "created_unix": int(time.time()),
    }
    save_model(out, net, meta)
    say(f"trained in {t_train:.1f} s (total {total:.1f} s incl. paths and dataset); test (held-out paths): "
        f"accuracy {test['accuracy']}, rmse {test['rmse']}")
    say(f"model written to {out}")
    return {
        "model": str(out),
        "seconds": {"total": round(total, 2), "train": round(t_train, 2), "paths": round(t_paths, 2), "dataset": round(t_ds, 2),
                    "cpu_main_process": round(cpu, 2)},
        "test_heldout_paths": {"accuracy": test["accuracy"], "rmse": test["rmse"], "confusion": test["confusion"]},
        "label_protocol": labels,
        "protocol": protocol,
        "training_set_hash": ds.dataset_hash,
        "parameters": int(np.int64(parameter_count(net))),
    }


def _cmd_train(args: argparse.Namespace) -> int:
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
def eval_model(
    model: str | None, map_name: str, seed: int, count: int, labels: str | None = None, rotation: str = "none",
    workers: int | None = None, progress: bool = False, log: Any = None,
) -> dict[str, Any]:
    import numpy as np

    from shared.behaviour.classifier import derive_seed, evaluate
    from shared.behaviour.dataset import DatasetConfig, build_dataset

    clf = _load_classifier(model)
    meta = clf.meta
    path_seed = derive_seed(EVAL_NS, seed)
    train_seeds = meta.get("train_seeds", {})
    if path_seed in train_seeds.get("path_seeds", []):
        raise CLIError(f"eval seed {seed} gives path seed {path_seed}, which model {meta.get('name')} was trained on; pick another --seed")
    if log is not None and seed == train_seeds.get("seed"):
        print(f"note: --seed {seed} equals the training seed; eval paths use the disjoint '{EVAL_NS}' seed namespace "
              f"(path seed {path_seed} ≠ training path seeds {train_seeds.get('path_seeds')})", file=log)
    fmap = load_map_arg(map_name)
    ps = cross_paths(fmap, count, path_seed, workers, progress, use_cache=False)
    protocol = labels or clf.label_protocol
    thr = meta.get("thresholds", {})
    dcfg = DatasetConfig.from_settings(
        label_protocol=protocol, stride=1, split=(0.0, 0.0, 1.0), rotation=rotation, rotation_seed=seed,
        **{k: v for k, v in thr.items() if k in ("turn_threshold_rad", "straight_threshold_rad")},
    )
    ds = build_dataset(ps, dcfg, map_hash=fmap.content_hash())
    res = evaluate(clf, ds.windows, ds.labels)
    return {
        "accuracy": res["accuracy"],
        "rmse": res["rmse"],
        "confusion": res["confusion"],
        "label_protocol": protocol,
        "windows": res["windows"],
        "scored_windows": res["scored_windows"],
        "ambiguous_windows": int(np.sum(ds.labels < 0)),
        "paths": len(ps),
        "map": fmap.name,
        "seed": seed,
        "path_seed": path_seed,
        "rotation": rotation,
        "model": meta.get("name"),
    }


def _cmd_eval(args: argparse.Namespace) -> int:
    res = eval_model(args.model, args.map, args.seed, args.paths, args.labels, args.rotation, args.workers,
                     _progress_enabled(args), sys.stderr)
    if not args.json:
        a = res["accuracy"]
        print(f"model {res['model']} on {res['paths']} fresh {res['map']} paths (seed {res['seed']}), labels {res['label_protocol']}:")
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
def read_track_csv(path: str | Path) -> tuple[list[float], list[float], list[float]]:
    """A CSV with header ``t,x,y`` (seconds, metres), one pose per row; strictly increasing t."""
    p = Path(path)
    if not p.is_file():
        raise CLIError(f"{path}: no such file")
    t: list[float] = []
    x: list[float] = []
    y: list[float] = []
    try:
        fh = p.open(encoding="utf-8-sig", newline="")
    except OSError as exc:
        raise CLIError(f"{path}: cannot open ({exc})") from exc
    with fh:
        reader = csv.reader(fh)
        try:
            header = next(reader, None)
            if header is None:
                raise CLIError(f"{path}:1: empty file; expected a header 't,x,y'")
            if [h.strip().lower() for h in header] != ["t", "x", "y"]:
                raise CLIError(f"{path}:1: header must be 't,x,y', got {','.join(header)!r}")
            for row in reader:
                ln = reader.line_num
                if not row or all(not c.strip() for c in row):
                    continue
                if len(row) != 3:
                    raise CLIError(f"{path}:{ln}: expected 3 values t,x,y, got {len(row)}")
                try:
                    vals = [float(c) for c in row]
                except ValueError:
                    raise CLIError(f"{path}:{ln}: not a number in {','.join(row)!r}") from None
                if not all(math.isfinite(v) for v in vals):
                    raise CLIError(f"{path}:{ln}: non-finite value in {','.join(row)!r}")
                if t and vals[0] <= t[-1]:
                    raise CLIError(f"{path}:{ln}: time {vals[0]} does not increase (previous {t[-1]})")
                t.append(vals[0])
                x.append(vals[1])
                y.append(vals[2])
        except UnicodeDecodeError as exc:
            raise CLIError(f"{path}: not a UTF-8 text file ({exc})") from exc
        except csv.Error as exc:
            raise CLIError(f"{path}:{reader.line_num}: malformed CSV ({exc})") from exc
    return t, x, y


def classify_track(clf: Any, t: list[float], x: list[float], y: list[float]) -> list[dict[str, float]]:
    """Live reconstruction + classifier on one track: one entry per window (x, y = its last sample)."""
    from shared.behaviour.reconstruction import PathReconstructor

    rec = PathReconstructor(n=clf.n, ds=clf.ds)
    out: list[dict[str, float]] = []
    for ti, xi, yi in zip(t, x, y):
        w = rec.push(ti, xi, yi)
        if w is None:
            continue
        p, _ = clf.classify_one(w.features)
        out.append({"t": w.t, "s": round(w.s, 6), "x": round(w.x, 6), "y": round(w.y, 6),
                    "p_left": float(p[0]), "p_right": float(p[1]), "p_straight": float(p[2])})
    return out


def _cmd_classify_track(args: argparse.Namespace) -> int:
    tracks = [(f, read_track_csv(f)) for f in args.files]  # validate every file before any work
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
def bench_infer(model: str | None, singles: int = 5000, batch: int = 200_000, threads: int | None = None,
                batch_threads: int | None = None) -> dict[str, Any]:
    import numpy as np
    import torch

    from shared.behaviour.dataset import synthetic_turn_paths
    from shared.behaviour.windows import sliding_windows

    clf = _load_classifier(model, threads=threads)
    ps = synthetic_turn_paths(60, seed=123)
    w = np.concatenate([sliding_windows(p.x, p.y, p.theta, p.kappa, n=clf.n) for p in ps.paths])
    reps = int(np.ceil(batch / len(w)))
    wb = np.ascontiguousarray(np.tile(w, (reps, 1, 1))[:batch])
    for i in range(200):  # warm-up
        clf.classify_one(w[i % len(w)])
    lat = np.empty(singles)
    pc = time.perf_counter_ns
    for i in range(singles):
        x = w[i % len(w)]
        t0 = pc()
        clf.classify_one(x)
        lat[i] = pc() - t0
    # single-window torch path (for reference)
    lt = np.empty(min(singles, 2000))
    with torch.inference_mode():
        for i in range(len(lt)):
            x = torch.from_numpy(w[i % len(w)][None])
            t0 = pc()
            clf.net(x)
            lt[i] = pc() - t0
    if batch_threads is not None:
        clf.set_threads(batch_threads)
    clf.classify(wb[:20000])
    best = math.inf
    for _ in range(3):
        t0 = time.perf_counter()
        clf.classify(wb)
        best = min(best, time.perf_counter() - t0)
    return {
        "single_us_p50": float(np.percentile(lat, 50) / 1e3),
        "single_us_p99": float(np.percentile(lat, 99) / 1e3),
        "batch_windows_per_s": float(batch / best),
        "single_torch_us_p50": float(np.percentile(lt, 50) / 1e3),
        "single_torch_us_p99": float(np.percentile(lt, 99) / 1e3),
        "singles": singles,
        "batch": batch,
        "threads": torch.get_num_threads(),
        "single_path": "numpy",
        "model": clf.meta.get("name"),
    }


def _cmd_bench_infer(args: argparse.Namespace) -> int:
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
    try:
        res = evaluate_all(clf, args.root, progress=_progress_enabled(args))
    except PedestrianDataError as exc:
        raise CLIError(str(exc)) from exc
    res["seconds"] = time.perf_counter() - t0
    res["model"] = clf.meta.get("name")
    if not args.json:
        print("| dataset | windows | scored | agreement | raw L/R/S/ambiguous | predicted L/R/S |")
        print("|---|---|---|---|---|---|")
        for name, r in res["datasets"].items():
            rc, pc = r["raw_counts"], r["pred_counts"]
            print(f"| {name} | {r['windows']} | {r['scored']} | {r['agreement']:.3f} | "
                  f"{rc['left']}/{rc['right']}/{rc['straight']}/{rc['ambiguous']} | {pc['left']}/{pc['right']}/{pc['straight']} |")
        o = res["overall"]
        print(f"| **all** | {o['windows']} | {o['scored']} | {o['agreement']:.3f} | | |")
    else:
        _print_json(res)
    return 0


# ---------------------------------------------------------------------------- registration
def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help="train the behaviour classifier (Net1 autoencoder + Net2) on cross-map paths")
    p.add_argument("--map", default="cross", help="map name or file (default: cross)")
    p.add_argument("--protocol", choices=("default", "paper"), default="default",
                   help="default: tuned (≈1 min); paper: Adam 1e-3, batch 64, 300+300 epochs, frozen encoder")
    p.add_argument("--labels", choices=("geometric", "paper"), default=None, help="window label protocol (default: settings.windows.label_protocol)")
    p.add_argument("--out", required=True, help="output directory, e.g. models/NAME")
    p.add_argument("--seed", type=int, default=None, help="training seed (default settings.classifier.seed)")
    p.add_argument("--paths", type=int, default=None, help="cross paths to generate (default settings.classifier.train_paths)")
    p.add_argument("--rotation", choices=("none", "random"), default=None, help="rotation augmentation (default settings.classifier.rotation)")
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
    p.add_argument("--labels", choices=("geometric", "paper"), default=None, help="label protocol to score (default: the model's)")
    p.add_argument("--rotation", choices=("none", "random"), default="none", help="rotate every test path by a random angle")
    p.add_argument("--workers", type=int, default=None)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_cmd_eval)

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
