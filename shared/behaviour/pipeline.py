"""The offline classifier pipelines behind ``humanav train`` and ``humanav eval``.

:func:`train_model`: cross-protocol paths on a map (:func:`shared.planning.path_sets.cross_paths`,
cached) → window dataset → Net1 autoencoder + Net2 head (:mod:`shared.behaviour.training`) → test
metrics on held-out paths → a model directory with metadata recording every seed and hash.
:func:`eval_model`: a saved model on fresh paths drawn from a seed namespace disjoint from the
training one. Both take settings defaults for ``None`` arguments; torch is imported on call.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

from shared.behaviour.classifier import load_model
from shared.maps.loading import load_map
from shared.planning.path_sets import cross_paths, default_cache_dir
from shared.settings import get_settings

#: seed namespaces of the training and the evaluation paths (:func:`shared.behaviour.classifier.derive_seed`).
TRAIN_NS, EVAL_NS = "train", "eval"
#: what of the path set's metadata a model's metadata keeps.
PATHS_META_KEYS = ("generator", "protocol", "seed", "count", "map_name", "map_hash", "stats")


class PipelineError(ValueError):
    """A pipeline cannot run as asked (unknown protocol, evaluation seed that the model was trained on)."""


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
    cache_dir: Path | None = None,
) -> dict[str, Any]:
    """The whole ``humanav train``: cross paths (cached) → window dataset → Net1/Net2 → test metrics on
    held-out paths → the model directory ``out`` (weights + metadata with every seed and hash).

    ``None`` arguments take their settings defaults; progress lines go to ``log`` (a file), a tqdm bar
    to stderr with ``progress``. Returns the summary ``humanav train --json`` prints. Raises MapError,
    PathError (no cross layout), PipelineError (unknown protocol)."""
    import numpy as np
    import torch

    from shared.behaviour.classifier import Classifier, derive_seed, evaluate, save_model
    from shared.behaviour.dataset import TEST, DatasetConfig, build_dataset
    from shared.behaviour.nets import NetConfig, parameter_count
    from shared.behaviour.training import TrainConfig, train

    def say(msg: str) -> None:
        if log is not None:
            print(msg, file=log, flush=True)

    s = get_settings()
    seed = s.classifier.seed if seed is None else int(seed)
    labels = labels or s.windows.label_protocol
    rotation = rotation or s.classifier.rotation
    count = paths or s.classifier.train_paths
    t0 = time.perf_counter()
    c0 = time.process_time()
    fmap = load_map(map_name)
    path_seed = derive_seed(TRAIN_NS, seed)
    ps = cross_paths(fmap, count, path_seed, workers, progress, use_cache, cache_dir=cache_dir)
    t_paths = time.perf_counter() - t0
    say(f"paths: {len(ps)} cross-protocol paths on {fmap.name!r} (seed {path_seed}) in {t_paths:.1f} s")

    dcfg = DatasetConfig.from_settings(
        label_protocol=labels, split_seed=seed, rotation=rotation, rotation_copies=s.classifier.rotation_copies,
        rotation_seed=seed,
    )
    t1 = time.perf_counter()
    ds = build_dataset(ps, dcfg, map_hash=fmap.content_hash())
    ds_path = (cache_dir or default_cache_dir()) / f"dataset-{ds.dataset_hash[:20]}.npz"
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
        raise PipelineError(f"unknown training protocol {protocol!r} (default | paper)")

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
        "paths_meta": {k: v for k, v in ps.meta.items() if k in PATHS_META_KEYS},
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


def eval_model(
    model: str | None, map_name: str, seed: int, count: int, labels: str | None = None, rotation: str = "none",
    workers: int | None = None, progress: bool = False, log: Any = None,
) -> dict[str, Any]:
    """``humanav eval``: a trained model on ``count`` fresh cross paths from the ``eval`` seed namespace
    (disjoint from the training paths; a collision is refused). Returns accuracy, rmse, confusion and
    counts. Raises ClassifierError (no such model), PipelineError (seed collision), MapError, PathError."""
    import numpy as np

    from shared.behaviour.classifier import derive_seed, evaluate
    from shared.behaviour.dataset import DatasetConfig, build_dataset

    clf = load_model(model, threads=get_settings().classifier.torch_threads)
    meta = clf.meta
    path_seed = derive_seed(EVAL_NS, seed)
    train_seeds = meta.get("train_seeds", {})
    if path_seed in train_seeds.get("path_seeds", []):
        raise PipelineError(f"eval seed {seed} gives path seed {path_seed}, which model {meta.get('name')} was trained on; "
                            "pick another --seed")
    if log is not None and seed == train_seeds.get("seed"):
        print(f"note: --seed {seed} equals the training seed; eval paths use the disjoint '{EVAL_NS}' seed namespace "
              f"(path seed {path_seed} ≠ training path seeds {train_seeds.get('path_seeds')})", file=log)
    fmap = load_map(map_name)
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


# ---------------------------------------------------------------------------- calibrate
CALIB_NS = "calib"


def _synthetic_windows(fmap: Any, ns: str, seed: int, count: int, workers: int | None) -> Any:
    from shared.behaviour.classifier import derive_seed
    from shared.behaviour.dataset import DatasetConfig, build_dataset

    ps = cross_paths(fmap, count, derive_seed(ns, seed), workers, False, use_cache=True)
    dcfg = DatasetConfig.from_settings(label_protocol="geometric", stride=1, split=(0.0, 0.0, 1.0), rotation="random",
                                       rotation_seed=seed)  # fmt: skip
    return build_dataset(ps, dcfg, map_hash=fmap.content_hash()).windows


def _track_windows(tracks: Any) -> Any:
    import numpy as np

    from shared.behaviour.pedestrians import segments, track_windows
    from shared.behaviour.reconstruction import PathReconstructor

    rec = PathReconstructor()
    out = []
    for tr in tracks:
        for t, x, y in segments(tr, rec.max_gap, rec.max_dt):
            out += [w.features for w in track_windows(t, x, y, rec)]
    return np.stack(out) if out else np.zeros((0, 5, 12), np.float32)


def calibrate_model(model: str | None = None, *, fit: str = "synthetic+pedestrians", seed: int = 1, paths: int = 300,
                    eval_paths: int = 600, write: bool = False, workers: int | None = None) -> dict[str, Any]:
    """Expected calibration error of a model's class probabilities on held-out windows — the ambiguous label band
    included (:mod:`shared.behaviour.calibration`) — before and after temperature scaling.

    Windows: synthetic cross paths from the ``calib`` seed namespace (fitting) and the ``eval`` one (scoring), both
    disjoint from the training paths and randomly rotated; real people: ETH/UCY (``pedestrians``) and THÖR3 through
    the live reconstruction, each window's target from its own heading change (the kit beside the checkout; a set
    that is missing is reported as such). ``fit``: ``synthetic`` (T on the calibration windows), ``pedestrians``
    (T on ETH/UCY), ``synthetic+pedestrians`` (both, equal weight) or ``none``. THÖR3 is never fitted on. With
    ``write`` the temperature and this report go into the model's metadata (the weights are unchanged)."""
    import json

    import numpy as np

    from shared.behaviour.calibration import apply_temperature, expected_calibration_error, fit_temperature, window_targets
    from shared.behaviour.classifier import METADATA_FILE
    from shared.behaviour.pedestrians import (
        PedestrianDataError,
        dataset_files,
        read_thor_tracks,
        read_tracks,
        thor3_root,  # fmt: skip
    )
    from shared.common.files import atomic_write_text

    if fit not in ("synthetic", "pedestrians", "synthetic+pedestrians", "none"):
        raise PipelineError(f"unknown calibration fit {fit!r}; choose synthetic, pedestrians, synthetic+pedestrians or none")
    clf = load_model(model, threads=get_settings().classifier.torch_threads)
    t_old = clf.temperature
    clf.temperature = 1.0  # score and fit on the model's own probabilities
    fmap = load_map("cross")
    sets: dict[str, Any] = {"synthetic_calibration": _synthetic_windows(fmap, CALIB_NS, seed, paths, workers),
                            "synthetic_eval": _synthetic_windows(fmap, EVAL_NS, seed, eval_paths, workers)}  # fmt: skip
    missing: dict[str, str] = {}
    try:
        sets["eth_ucy"] = _track_windows([t for f in dataset_files() for t in read_tracks(f)])
    except PedestrianDataError as exc:
        missing["eth_ucy"] = str(exc)
    thor = thor3_root() / "thor3_exp3_run2.csv"
    if thor.is_file():
        sets["thor3"] = _track_windows(read_thor_tracks(thor))
    else:
        missing["thor3"] = f"{thor}: not found"
    probs = {k: clf.classify(w)[0] if len(w) else np.zeros((0, 3)) for k, w in sets.items()}
    targets = {k: window_targets(w) for k, w in sets.items()}
    temperature = 1.0
    if fit != "none":
        parts = [("synthetic_calibration" if f == "synthetic" else "eth_ucy") for f in fit.split("+")]
        for p in parts:
            if p not in probs or not len(probs[p]):
                raise PipelineError(f"cannot fit on {p}: {missing.get(p, 'no windows')}")
        n = min(len(probs[p]) for p in parts)
        rng = np.random.default_rng(seed)
        idx = {p: rng.choice(len(probs[p]), n, replace=False) for p in parts}
        temperature = fit_temperature(np.concatenate([probs[p][idx[p]] for p in parts]),
                                      np.concatenate([targets[p][idx[p]] for p in parts]))  # fmt: skip
    report: dict[str, Any] = {"fit": fit, "temperature": round(float(temperature), 4), "previous_temperature": t_old,
                              "seed": seed, "missing": missing, "sets": {}}  # fmt: skip
    for k in sets:
        amb = (targets[k][:, 2] > 0) & (targets[k][:, 2] < 1)
        raw = expected_calibration_error(probs[k], targets[k])
        cal = expected_calibration_error(apply_temperature(probs[k], temperature), targets[k]) if len(probs[k]) else raw
        report["sets"][k] = {"windows": raw["windows"], "ambiguous_windows": int(amb.sum()), "ece_raw": raw["ece"],
                             "ece_calibrated": cal["ece"], "fitted_on": k in (
                                 ["synthetic_calibration"] * ("synthetic" in fit) + ["eth_ucy"] * ("pedestrians" in fit))}
    if write:
        d = Path(clf.meta["_dir"])
        meta = json.loads((d / METADATA_FILE).read_text(encoding="utf-8"))
        meta["temperature"] = report["temperature"]
        meta["calibration"] = report
        atomic_write_text(d / METADATA_FILE, json.dumps(meta, indent=2, sort_keys=True) + "\n")
        report["written"] = str(d / METADATA_FILE)
    return report
