"""CLI: ``humanav assess`` (recorded walks through the guidance, open loop) and ``humanav tracks import``
(data sets → ``t,x,y`` track files). The work is :mod:`shared.sim.assess` and :mod:`shared.sim.recorded`."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from services.cli import CLIError, load_map_arg


def _point(s: str) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in s.split(","))
    except ValueError:
        raise CLIError(f"--goal must be X,Y in metres, got {s!r}") from None
    return x, y


def _say(args: argparse.Namespace) -> Any:
    return lambda m: print(m, file=sys.stderr, flush=True)


def _table(res: dict[str, Any], laws: list[str]) -> str:
    rows = [["file", "length m", "assessed s", *[f"{c} interv" for c in laws]]]
    for r in res["tracks"]:
        if "error" in r:
            rows.append([r["file"], "-", "-", *["error"] * len(laws)])
            continue
        rows.append([r["file"], f"{r['length_m']:.1f}", f"{r['assessed_s']:.1f}",
                     *[f"{r['controllers'][c]['intervention']:.3f}" if r["controllers"][c]["intervention"] is not None else "-"
                       for c in laws]])  # fmt: skip
    w = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    return "\n".join("  ".join(c.ljust(n) for c, n in zip(row, w, strict=True)) for row in rows)


def cmd_assess(args: argparse.Namespace) -> int:
    from shared.behaviour.classifier import ClassifierError, load_model
    from shared.bmap.artefact import BehaviouralMap, BehaviouralMapError, model_identity
    from shared.bmap.cache import bmap_for
    from shared.settings import get_settings
    from shared.sim.assess import AssessError, assess_files, paired_ratio

    s = get_settings()
    fmap = load_map_arg(args.map)
    laws = [c.strip() for c in args.controllers.split(",") if c.strip()]
    try:
        model = load_model(args.model, threads=s.classifier.torch_threads)
    except ClassifierError as exc:
        raise CLIError(str(exc)) from exc
    try:
        if args.bmap:
            bmap, origin = BehaviouralMap.load(args.bmap, fmap=fmap, model_id=model_identity(model)), "given"
        else:
            bmap, origin = bmap_for(fmap, model, say=None if args.json else _say(args))
    except BehaviouralMapError as exc:
        raise CLIError(str(exc)) from exc
    kinds = [k.strip() for k in args.goals.split(",") if k.strip()]
    if not kinds or any(k not in ("own", "wrong") for k in kinds):
        raise CLIError(f"--goals takes own, wrong or own,wrong; got {args.goals!r}")
    if args.goal and kinds != ["own"]:
        raise CLIError("--goal X,Y gives every track one destination: it does not go with --goals wrong")
    runs: dict[str, dict[str, Any]] = {}
    try:
        for k in kinds:
            runs[k] = assess_files(args.files, fmap=fmap, bmap=bmap, model=model, settings=s,
                                   goal=_point(args.goal) if args.goal else None, wrong_goals=k == "wrong", seed=args.seed,
                                   laws=laws)  # fmt: skip
    except AssessError as exc:
        raise CLIError(str(exc)) from exc
    res = runs[kinds[0]]
    if len(runs) == 2:
        res = {"tracks": runs["own"]["tracks"], "tracks_wrong_goal": runs["wrong"]["tracks"],
               "summary": {**runs["own"]["summary"], "wrong_goal": runs["wrong"]["summary"],
                           "wrong_vs_own": paired_ratio(runs["own"]["tracks"], runs["wrong"]["tracks"], laws)}}  # fmt: skip
    res["summary"].update(map=fmap.name, bmap_id=bmap.bmap_id, bmap=origin, goals=",".join(kinds) if not args.goal else "given",
                          threshold_nm=s.sim.perception_threshold_nm, seed=args.seed)  # fmt: skip
    errors = [r for r in res["tracks"] + res.get("tracks_wrong_goal", []) if "error" in r]
    for r in errors:
        print(f"error: {r['error']}", file=sys.stderr)
    if args.json:
        print(json.dumps(res))
    else:
        print(_table(res, laws))
        for law, c in res["summary"]["controllers"].items():
            print(f"{law}: intervention {c['intervention_mean']} (mean over {c['tracks']} tracks), mean |τ| "
                  f"{c['mean_abs_torque_nm']} N·m, λ {c['lambda_mean']}, graded λ {c['graded_fraction']}")
        for k, v in res["summary"].items():
            if k.startswith("ratio_"):
                print(f"{k}: {v['value']} ({v['numerator']} / {v['denominator']})")
        for law, v in res["summary"].get("wrong_vs_own", {}).items():
            if law != "tracks":
                print(f"{law}: wrong goal ÷ own goal {v['value']} ({v['numerator']} / {v['denominator']}, "
                      f"{res['summary']['wrong_vs_own']['tracks']} tracks)")
    return 2 if errors else 0


def cmd_tracks_import(args: argparse.Namespace) -> int:
    from shared.sim.recorded import RecordedError, import_tracks

    try:
        r = import_tracks(args.file, args.format, args.out, min_length_m=args.min_length, margin_m=args.margin,
                          split_stops_s=args.split_at_stops, stop_radius_m=args.stop_radius)  # fmt: skip
    except RecordedError as exc:
        raise CLIError(str(exc)) from exc
    what = "walks" if args.split_at_stops > 0 else "tracks"
    print(f"{len(r.tracks)} {what} ≥ {args.min_length:g} m written to {args.out} ({r.skipped_short} shorter skipped)"
          + (f"; {r.split_tracks} tracks cut at {r.stops} stops" if args.split_at_stops > 0 else "")
          + (f"; open floor map {r.map_path}" if r.map_path else ""))
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("assess", help="recorded walks through the guidance (open loop): how hard would the walker push")
    p.add_argument("files", nargs="+", metavar="TRACK.csv", help="track files with header t,x,y")
    p.add_argument("--map", required=True, help="the floor map the tracks were recorded in (bundled name or file)")
    p.add_argument("--bmap", default=None, help="behavioural map .npz (default: the shipped one, else built once and cached)")
    p.add_argument("--model", default=None, help="classifier model (default settings.classifier.model)")
    p.add_argument("--goal", default=None, help="X,Y: one destination for every track (default: each track's last point)")
    p.add_argument("--goals", default="own",
                   help="own (each track's last point), wrong (the end of another track ≥ 4 m from its end and ≥ 60° off its "
                        "direction) or own,wrong (both, and their ratio over the same tracks)")
    p.add_argument("--seed", type=int, default=0, help="seed of the wrong-goal draw")
    p.add_argument("--controllers", default="behavioural,baseline,fixed-lambda", help="laws to compare (comma separated)")
    p.add_argument("--json", action="store_true", help="print {tracks, summary} as JSON on the last line")
    p.set_defaults(func=cmd_assess)
    t = sub.add_parser("tracks", help="recorded tracks: import a data set as t,x,y files")
    tsub = t.add_subparsers(dest="tracks_cmd", metavar="CMD")
    t.set_defaults(func=lambda a: (t.print_help(), 2)[1])
    i = tsub.add_parser("import", help="THÖR or ETH/UCY file → one t,x,y CSV per person (+ an open floor map for ETH/UCY)")
    i.add_argument("file")
    i.add_argument("--format", choices=("thor", "eth-ucy"), required=True)
    i.add_argument("--out", required=True, help="output directory")
    i.add_argument("--min-length", type=float, default=4.0, help="skip tracks shorter than this (m, path length)")
    i.add_argument("--margin", type=float, default=2.0, help="eth-ucy: open floor = the tracks' extent plus this margin (m)")
    i.add_argument("--split-at-stops", type=float, default=0.0, metavar="S",
                   help="cut each track into its walks where the person stands still at least S seconds (0: whole tracks)")
    i.add_argument("--stop-radius", type=float, default=0.3, help="standing still = staying within this radius (m)")
    i.set_defaults(func=cmd_tracks_import)
