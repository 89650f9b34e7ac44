"""Behavioural-map build jobs, each in its own OS process (the API never blocks on a build).

:class:`JobManager` (inside the API) creates a job row, starts
``python -m services.api.jobs --data-dir D --job J`` in a new session and watches it; at most
``settings.api.max_jobs`` run at once, the rest wait as ``queued``. Cancel = terminate the
process (SIGTERM, then SIGKILL) and mark the job ``cancelled``.

The worker (``main`` below) loads the job's map from the store, runs the job's target
(default :func:`build_bmap_target`), writes its files into ``bmaps/<job_id>/`` and renames
that directory to ``bmaps/<artefact_id>/`` when complete; then one transaction registers the
artefact, marks the job done and makes the artefact the map's active behavioural map.
Progress (``fraction`` 0…1, ``stage``) is written to the job's row (throttled). A worker whose
parent (the API) dies exits by itself; the next API start marks its job failed.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import logging
import os
import signal
import subprocess
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from services.api.store import FINAL_JOB_STATES, JobRecord, Store, StoreError

log = logging.getLogger("humanav.api.jobs")

DEFAULT_TARGET = "services.api.jobs:build_bmap_target"
Progress = Callable[..., None]


@dataclass
class BuildResult:
    """What a job target returns: the artefact's main file (relative to its directory) and a summary."""

    filename: str
    map_hash: str
    model_id: str = ""
    summary: dict[str, Any] = field(default_factory=dict)


# ---------------------------------------------------------------------- the real target
def _progress_bars(progress: Progress) -> Any:
    """Route the builder's tqdm bars (its only progress output) to ``progress``.

    The builder reports progress through tqdm bars (``progress=True``); inside this worker
    process ``tqdm.tqdm`` is swapped for a subclass that forwards each bar's ``n/total`` and
    ``desc``. The overall fraction is an estimate that only grows (the number of coverage
    rounds is not known in advance).
    """
    import tqdm as tqdm_mod

    base = tqdm_mod.tqdm
    state = {"bars": 0, "best": 0.05}

    class Bar(base):  # type: ignore[misc, valid-type]
        def __init__(self, *a: Any, **kw: Any) -> None:
            kw["disable"] = False
            kw["file"] = open(os.devnull, "w")  # noqa: SIM115 - closed with the bar
            kw["mininterval"] = 0.2
            super().__init__(*a, **kw)
            state["bars"] += 1
            self._report()

        def _report(self) -> None:
            total = self.total or 0
            frac_bar = (self.n / total) if total else 0.0
            done = state["bars"] - 1 + frac_bar
            est = 0.05 + 0.9 * done / (done + 2.0)
            state["best"] = max(state["best"], min(est, 0.95))
            unit = self.unit or "it"
            stage = f"{self.desc or 'building'}: {self.n}/{total or '?'} {unit}" if total else (self.desc or "building")
            progress(state["best"], stage)

        def update(self, n: float | None = 1) -> bool | None:
            r = super().update(n)
            self._report()
            return r

        def close(self) -> None:
            f = getattr(self, "fp", None)
            super().close()
            with contextlib.suppress(Exception):
                f.close()  # type: ignore[union-attr]

    tqdm_mod.tqdm = Bar
    return base


def build_bmap_target(fmap: Any, params: dict[str, Any], out_dir: Path, progress: Progress) -> BuildResult:
    """Build a behavioural map of ``fmap`` with the classifier named in params (default: settings)."""
    from services.api.bmap_access import geometry_key, summarise
    from shared.behaviour.classifier import load_model
    from shared.bmap import build as bm
    from shared.settings import get_settings

    settings = get_settings()
    progress(0.01, "loading the classifier")
    model = load_model(params.get("model") or settings.classifier.model)
    progress(0.05, "building")
    _progress_bars(progress)
    kwargs: dict[str, Any] = {"seed": int(params.get("seed", 0)), "progress": True, "map_source": fmap.name}
    if params.get("workers"):
        kwargs["workers"] = int(params["workers"])
    bmap = bm.build_behavioural_map(fmap, model, **kwargs)
    progress(0.98, "saving")
    path = bmap.save(out_dir / "bmap.npz")
    summary = summarise(bmap)
    summary["geometry_key"] = geometry_key(fmap)
    return BuildResult(filename=Path(path).name, map_hash=bmap.map_hash, model_id=bmap.model_id, summary=summary)


# ---------------------------------------------------------------------- manager (in the API)
@dataclass
class _Running:
    job_id: str
    proc: subprocess.Popen[bytes]
    tail: deque[str]
    reader: threading.Thread


class JobManager:
    def __init__(self, store: Store, *, max_jobs: int = 1, target: str = DEFAULT_TARGET, poll_s: float = 0.2) -> None:
        self.store = store
        self.max_jobs = max_jobs
        self.target = target
        self.poll_s = poll_s
        self._running: dict[str, _Running] = {}
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._monitor, name="api-jobs", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ API
    def start(self, map_id: str, params: dict[str, Any], *, target: str | None = None) -> JobRecord:
        running = [j for j in self.store.list_jobs(map_id) if j.state not in FINAL_JOB_STATES]
        if running:
            raise StoreError(f"map {map_id!r} already has a build job {running[0].id} ({running[0].state})", 409)
        job = self.store.create_job(map_id, "bmap", {**params, "_target": target or self.target})
        self._schedule()
        return self.store.get_job(job.id)

    def cancel(self, job_id: str) -> JobRecord:
        job = self.store.get_job(job_id)
        if job.state in FINAL_JOB_STATES:
            raise StoreError(f"job {job_id} already finished ({job.state})", 409)
        with self._lock:
            r = self._running.pop(job_id, None)
        self.store.update_job(job_id, state="cancelled", stage="cancelled", error="cancelled by request")
        if r is not None:
            _terminate(r.proc)
        import shutil

        shutil.rmtree(self.store.root / "bmaps" / job_id, ignore_errors=True)  # the partial output
        self._schedule()
        return self.store.get_job(job_id)

    def shutdown(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        with self._lock:
            running = list(self._running.values())
            self._running.clear()
        for r in running:
            self.store.update_job(r.job_id, state="failed", error="the API stopped during the build")
            _terminate(r.proc)

    def running(self) -> list[str]:
        with self._lock:
            return list(self._running)

    # ------------------------------------------------------------------ internals
    def _spawn(self, job: JobRecord) -> None:
        argv = [sys.executable, "-m", "services.api.jobs", "--data-dir", str(self.store.root), "--job", job.id]
        proc = subprocess.Popen(
            argv, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )  # fmt: skip
        tail: deque[str] = deque(maxlen=40)

        def read() -> None:
            assert proc.stdout is not None
            for raw in proc.stdout:
                tail.append(raw.decode("utf-8", "replace").rstrip())

        reader = threading.Thread(target=read, name=f"job-log-{job.id}", daemon=True)
        reader.start()
        with self._lock:
            self._running[job.id] = _Running(job.id, proc, tail, reader)
        self.store.update_job(job.id, state="running", stage="starting", pid=proc.pid)

    def _schedule(self) -> None:
        with self._lock:
            free = self.max_jobs - len(self._running)
            if free <= 0:
                return
            queued = [j for j in self.store.list_jobs() if j.state == "queued"]
            for j in queued[:free]:
                try:
                    self._spawn(j)
                except OSError as exc:
                    self.store.update_job(j.id, state="failed", error=f"cannot start the build process: {exc}")

    def _reap(self) -> None:
        with self._lock:
            done = [r for r in self._running.values() if r.proc.poll() is not None]
            for r in done:
                self._running.pop(r.job_id, None)
        for r in done:
            r.reader.join(1.0)
            code = r.proc.returncode
            job = self.store.get_job(r.job_id)
            if job.state not in FINAL_JOB_STATES:
                last = next((ln for ln in reversed(r.tail) if ln.strip()), "")
                self.store.update_job(
                    r.job_id, state="failed", error=f"build process exited with code {code}: {last[-300:]}".strip()
                )

    def _monitor(self) -> None:
        while not self._stop.wait(self.poll_s):
            try:
                self._reap()
                self._schedule()
            except Exception:  # noqa: BLE001 - keep monitoring
                log.exception("job monitor failed")


def _terminate(proc: subprocess.Popen[bytes], timeout: float = 3.0) -> None:
    if proc.poll() is not None:
        return
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGTERM)
    try:
        proc.wait(timeout)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(5)


# ---------------------------------------------------------------------- worker process
def _load_target(target: str) -> Callable[..., BuildResult]:
    mod, _, name = target.partition(":")
    if not name:
        raise ValueError(f"job target {target!r} must look like 'module:function'")
    return getattr(importlib.import_module(mod), name)  # type: ignore[no-any-return]


def _parent_watch(ppid: int) -> None:
    while True:
        if os.getppid() != ppid:
            os._exit(3)
        time.sleep(0.5)


def run_job(store: Store, job_id: str) -> int:
    job = store.get_job(job_id)
    if job.state in FINAL_JOB_STATES:
        return 0
    fmap = store.load_map(job.map_id)
    map_rec = store.get_map(job.map_id)
    part = store.root / "bmaps" / job_id
    part.mkdir(parents=True, exist_ok=True)
    last = [0.0, -1.0]

    def progress(*args: Any, **kwargs: Any) -> None:
        """progress(fraction, stage) — also accepts (stage, fraction) and keyword forms."""
        frac: float | None = kwargs.get("fraction")
        stage: str | None = kwargs.get("stage")
        for a in args:
            if isinstance(a, (int, float)) and not isinstance(a, bool):
                frac = float(a)
            elif isinstance(a, str):
                stage = a
        now = time.monotonic()
        if frac is None:
            frac = last[1] if last[1] >= 0 else 0.0
        frac = min(max(frac, 0.0), 1.0)
        if now - last[0] < 0.2 and frac < 1.0 and stage is None:
            return
        last[0], last[1] = now, frac
        fields: dict[str, Any] = {"fraction": frac}
        if stage is not None:
            fields["stage"] = str(stage)[:120]
        store.update_job(job_id, **fields)

    target = _load_target(str(job.params.get("_target") or DEFAULT_TARGET))
    params = {k: v for k, v in job.params.items() if not k.startswith("_")}
    try:
        result = target(fmap, params, part, progress)
    except Exception as exc:  # noqa: BLE001 - the error goes into the job row
        log.exception("build failed")
        store.update_job(job_id, state="failed", error=f"{type(exc).__name__}: {exc}"[:500])
        return 1
    if store.get_job(job_id).state in FINAL_JOB_STATES:  # cancelled meanwhile
        return 0
    artefact_id = "bmap-" + job_id.removeprefix("job-")
    final = store.artefact_dir(artefact_id)
    from shared.common.files import publish_dir

    publish_dir(part, final)  # every file fsynced, renamed whole, the parent fsynced
    from services.api.bmap_access import geometry_key

    result.summary.setdefault("geometry_key", geometry_key(fmap))
    if map_rec.content_hash != store.get_map(job.map_id).content_hash:
        result.summary["note"] = "the map was edited during the build"
    store.add_artefact(
        job.map_id, artefact_id, f"bmaps/{artefact_id}/{result.filename}", map_hash=result.map_hash,
        model_id=result.model_id, summary=result.summary, job_id=job_id, activate=True,
    )  # fmt: skip
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="humanav API build-job worker (started by the API)")
    ap.add_argument("--data-dir", required=True)
    ap.add_argument("--job", required=True)
    args = ap.parse_args(argv)
    logging.basicConfig(level="INFO", format="%(asctime)s %(levelname)s job: %(message)s", stream=sys.stderr)
    threading.Thread(target=_parent_watch, args=(os.getppid(),), daemon=True).start()
    signal.signal(signal.SIGTERM, lambda *_: os._exit(143))
    store = Store(args.data_dir, recover=False)
    try:
        return run_job(store, args.job)
    finally:
        store.close()


if __name__ == "__main__":
    sys.exit(main())
