"""Classifier benchmark behind ``humanav bench infer``: single-window latency and batch throughput.

Windows come from synthetic turn paths (:func:`shared.behaviour.dataset.synthetic_turn_paths`, fixed
seed), so every run measures the same inputs. Timings are returned, never asserted.
"""

from __future__ import annotations

import math
import time
from typing import Any

from shared.behaviour.classifier import load_model
from shared.settings import get_settings


def bench_infer(model: str | None, singles: int = 5000, batch: int = 200_000, threads: int | None = None,
                batch_threads: int | None = None) -> dict[str, Any]:
    """Single-window latency (numpy path, and the torch path for reference) over ``singles`` calls and the
    best-of-3 batch throughput on ``batch`` windows; ``humanav bench infer`` prints it. Raises ClassifierError."""
    import numpy as np
    import torch

    from shared.behaviour.dataset import synthetic_turn_paths
    from shared.behaviour.windows import sliding_windows

    clf = load_model(model, threads=threads if threads is not None else get_settings().classifier.torch_threads)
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
