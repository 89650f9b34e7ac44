"""One demo from its runs to its files: load the maps, run every :class:`~services.demo.plan.RunSpec` (in
this process, :mod:`services.demo.in_process`, or through the real stack, :mod:`services.demo.stack`),
summarise (:func:`shared.sim.metrics.summary`), write ``metrics.json``, ``runs/*.npz`` and the plots."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from services.demo.plan import DemoError, RunSpec, failed_run
from services.demo.stack import Results, progress_line, run_stack, say_stderr


def run_all_in_process(specs: list[RunSpec], ctx: dict[str, Any], say: Callable[[str], None] = say_stderr) -> Results:
    """Every run in this process, one after another (:func:`services.demo.in_process.run_in_process`)."""
    from services.demo.in_process import run_in_process

    say(f"demo: {len(specs)} runs in this process (no bus, ground-truth pose)")
    results: Results = []
    for spec in specs:
        t = time.monotonic()
        try:
            r = run_in_process(spec, ctx)
        except Exception as exc:  # noqa: BLE001 - one failed run does not stop the others
            r = failed_run(spec, exc)
        results.append((spec.index, r))
        say(progress_line(spec, r, time.monotonic() - t))
    return results


def run_demo(specs: list[RunSpec], settings: Any, out: Path, *, in_process: bool = False, parallel: int = 2,
             no_api: bool = False, verbose: bool = False, timeout: float | None = None, plots: bool = True,
             say: Callable[[str], None] = say_stderr) -> dict[str, Any] | None:  # fmt: skip
    """``{"runs": [...], "summary": {...}}`` of the runs (also in ``out/metrics.json``); None when the stack
    did not start (said). ``timeout`` per run defaults to the run's own limit (``scenario.timeout_s``), else
    ``sim.mission_timeout_s``. Raises :class:`DemoError` for a map that cannot be loaded."""
    from services.demo.records import save_metrics, save_records
    from shared.maps.loading import load_map
    from shared.sim.metrics import summary

    out.mkdir(parents=True, exist_ok=True)
    maps = {}
    for s in specs:
        if s.map not in maps:
            try:
                maps[s.map] = load_map(s.map)
            except Exception as exc:  # noqa: BLE001
                raise DemoError(f"cannot load map {s.map!r}: {exc}") from None
    from shared.behaviour.classifier import ClassifierError, load_model
    from shared.bmap.artefact import BehaviouralMapError
    from shared.bmap.cache import bmap_with_path

    try:
        model = load_model(settings.classifier.model, threads=settings.classifier.torch_threads)
        bmaps = {m: bmap_with_path(fm, model, say=say) for m, fm in maps.items()}  # shipped, else cached or built once
    except (ClassifierError, BehaviouralMapError) as exc:
        raise DemoError(str(exc)) from None
    ctx: dict[str, Any] = {"settings": settings, "maps": maps, "records": {}, "no_api": no_api, "out": out,
                           "timeout": timeout or settings.sim.mission_timeout_s, "timeout_given": timeout is not None,
                           "model": model,
                           "bmaps": {m: b for m, (b, _p, _o) in bmaps.items()},
                           "bmap_paths": {m: p for m, (_b, p, _o) in bmaps.items()}}  # fmt: skip
    t0 = time.monotonic()
    if in_process:
        results = run_all_in_process(specs, ctx, say)
    else:
        results = run_stack(specs, ctx, parallel=parallel, no_api=no_api, verbose=verbose, say=say)
    if results is None:
        return None
    runs = [r for _, r in sorted(results, key=lambda x: x[0])]
    good = [r for r in runs if "error" not in r]
    summ: dict[str, Any] = {}
    by_map: dict[str, Any] = {}
    if good:
        summ = summary(good)
        for m in maps:
            rs = [r for r in good if r["map"] == m]
            if rs and len(maps) > 1:
                by_map[m] = summary(rs)
        if by_map:
            summ["by_map"] = by_map
    summ["runs_failed"] = len(runs) - len(good)
    if ctx.get("global_notes"):
        summ["notes"] = ctx["global_notes"]
    summ["wall_s"] = round(time.monotonic() - t0, 1)
    summ["perception_threshold_nm"] = settings.sim.perception_threshold_nm
    result = {"runs": runs, "summary": summ}
    save_metrics(out, result)
    save_records(out, ctx["records"])
    if plots and ctx["records"]:
        from services.demo.plots import plot_all, plot_crowd

        plot_all(out, ctx["records"], maps, ctx["bmaps"])
        plot_crowd(out, ctx["records"], maps, body_radius_m=settings.walker.body_radius_m,
                   body_offset_m=settings.walker.body_offset_m)  # fmt: skip
    return result
