"""Recording and replay: ``humanav record`` (the recorder in the foreground; ``export``, ``info``,
``recover``), ``humanav replay``, and ``humanav bench record`` / ``record-loop`` / ``replay``."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable

from services.cli import CLIError


def _csv(text: str | None) -> list[str] | None:
    if text is None:
        return None
    out = [t.strip() for t in text.split(",") if t.strip()]
    if not out:
        raise CLIError("--keys needs at least one key (comma-separated, e.g. odometry,wheels,markers)")
    return out


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "record", help="record the bus to MCAP files (the recorder service in the foreground); export, info, recover",
        description="Without a subcommand: run the recorder (as `humanav run recorder`) until Ctrl-C.",
    )
    p.add_argument("--keys", default=None,
                   help="comma-separated key expressions under humanav/<robot>/ (default record.keys: **)")
    p.add_argument("--dir", default=None, help="output directory (default record.dir or <api.data_dir>/recordings)")
    p.add_argument("--no-continuous", action="store_true", help="incident snapshots only, no rolling files")
    p.add_argument("--snapshot-s", type=float, default=None, help="seconds kept for incident snapshots (0 = none)")
    p.set_defaults(func=cmd_record)
    rs = p.add_subparsers(dest="record_cmd", metavar="SUBCOMMAND")
    e = rs.add_parser("export", help="copy a recording with JSON messages (Foxglove shows every field)")
    e.add_argument("file")
    e.add_argument("--json", dest="out", required=True, metavar="OUT.mcap", help="the JSON-encoded copy to write")
    e.add_argument("--compression", choices=["zstd", "lz4", "none"], default="zstd")
    e.set_defaults(func=cmd_export)
    i = rs.add_parser("info", help="channels, message counts, time span, metadata of a recording")
    i.add_argument("file")
    i.add_argument("--json", action="store_true")
    i.set_defaults(func=cmd_info)
    r = rs.add_parser("recover", help="complete a recording cut short (a killed recorder): every whole chunk kept")
    r.add_argument("file")
    r.add_argument("--out", default=None, help="write here instead of replacing FILE")
    r.set_defaults(func=cmd_recover)

    p = sub.add_parser("replay", help="publish a recording's payloads on the bus with their original spacing ÷ rate")
    p.add_argument("file")
    p.add_argument("--rate", type=float, default=1.0, help="speed factor (0 = as fast as possible, lossless)")
    p.add_argument("--keys", default=None,
                   help="comma-separated topics or key expressions under humanav/<robot>/ (default: all but heartbeats "
                        "and statuses; steering is never replayed)")  # fmt: skip
    p.add_argument("--start", type=float, default=0.0, help="skip the first S seconds of the recording")
    p.add_argument("--end", type=float, default=None, help="stop at E seconds after the recording's start")
    p.add_argument("--loop", action="store_true", help="start again at the end, until Ctrl-C")
    p.add_argument("--robot", default=None, metavar="NEW_ID", help="publish for this robot id (keys and robot_id)")
    p.add_argument("--no-restamp", action="store_true",
                   help="publish the bytes unchanged (receivers reject old stamps); default: stamps moved to now")
    p.add_argument("--realtime", action="store_true",
                   help="run under SCHED_FIFO (needs the privilege): punctual wake-ups, no spinning")
    p.add_argument("--json", action="store_true", help="summary JSON on the last line")
    p.set_defaults(func=cmd_replay)


def register_bench(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("record", help="recorder throughput: samples/s written to MCAP (in process and through the bus)")
    p.add_argument("--messages", type=int, default=200_000, help="samples written by the in-process run")
    p.add_argument("--seconds", type=float, default=5.0, help="duration of the through-the-bus run")
    p.add_argument("--rate", type=float, default=30_000.0, help="samples/s offered through the bus")
    p.add_argument("--nice", type=int, default=None, help="the recorder's nice level (default record.nice)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=bench_record)
    p = sub.add_parser("record-loop", help="bench loop p99 without and with the recorder, alternating, same run")
    p.add_argument("--seconds", type=float, default=10.0, help="measured seconds per round")
    p.add_argument("--rounds", type=int, default=2, help="rounds of (without, with)")
    p.add_argument("--rate", type=float, default=100.0)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=bench_record_loop)
    p = sub.add_parser("replay", help="replay timing at rate 1: received spacing vs recorded spacing (ms)")
    p.add_argument("--seconds", type=float, default=20.0, help="length of the synthetic recording")
    p.add_argument("--realtime", action="store_true", help="replay with `humanav replay --realtime`")
    p.add_argument("--rounds", type=int, default=2, help="replays (each beside a floor run), pooled")
    p.add_argument("--no-floor", action="store_true", help="skip the plain-zenoh publisher of the same schedule")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=bench_replay)


# ---------------------------------------------------------------------- record
def cmd_record(args: argparse.Namespace) -> int:
    from services.base import run_service
    from services.recorder import Recorder
    from shared.settings import RecordSettings, get_settings

    s = get_settings()
    upd = {}
    if args.keys is not None:
        upd["keys"] = _csv(args.keys)
    if args.dir is not None:
        upd["dir"] = args.dir
    if args.no_continuous:
        upd["continuous"] = False
    if args.snapshot_s is not None:
        upd["snapshot_s"] = args.snapshot_s
    settings = s.model_copy()
    try:
        settings.record = RecordSettings.model_validate({**s.record.model_dump(), **upd})
    except ValueError as exc:
        raise CLIError(f"record: {exc}") from exc
    return run_service(Recorder, settings, name="recorder")


def _recording(path: str) -> None:
    from pathlib import Path

    if not Path(path).is_file():
        raise CLIError(f"{path}: no such recording")


def cmd_export(args: argparse.Namespace) -> int:
    from shared.bus.mcap_io import RecordingError, export_json

    _recording(args.file)
    try:
        res = export_json(args.file, args.out, compression=args.compression)
    except RecordingError as exc:
        raise CLIError(str(exc)) from exc
    print(json.dumps(res))
    return 0


def cmd_info(args: argparse.Namespace) -> int:
    from shared.bus.mcap_io import RecordingError, summarise

    _recording(args.file)
    try:
        res = summarise(args.file)
    except RecordingError as exc:
        raise CLIError(str(exc)) from exc
    if args.json:
        print(json.dumps(res))
        return 0
    print(f"{res['path']}: {res['messages']} messages over {res['duration_s']:.2f} s, "
          f"{'complete' if res['complete'] else 'cut short (' + str(res['error']) + '): humanav record recover'}")  # fmt: skip
    for k, c in res["channels"].items():
        print(f"  {c['messages']:>8}  {k}  [{c['message_encoding']}, {c['schema']}]")
    hv = res["metadata"].get("humanav", {})
    if hv:
        print(f"  git {hv.get('git_revision', '?')}  started {hv.get('started_utc', '?')}  keys {hv.get('keys', '?')}")
    return 0


def cmd_recover(args: argparse.Namespace) -> int:
    from shared.bus.mcap_io import RecordingError, recover

    _recording(args.file)
    try:
        res = recover(args.file, args.out)
    except RecordingError as exc:
        raise CLIError(str(exc)) from exc
    print(json.dumps(res))
    return 0


# ---------------------------------------------------------------------- replay
def cmd_replay(args: argparse.Namespace) -> int:
    import signal
    import threading

    from shared.bus.keys import KeyError_, Keys
    from shared.bus.mcap_io import RecordingError, load_recording
    from shared.bus.replay import Replayer, ReplayError, select
    from shared.bus.session import BusError, open_bus
    from shared.common.realtime import realtime
    from shared.settings import get_settings

    _recording(args.file)
    if args.rate < 0:
        raise CLIError(f"--rate must be ≥ 0 (0 = as fast as possible), not {args.rate:g}")
    if args.robot is not None:
        try:
            Keys(args.robot)
        except KeyError_ as exc:
            raise CLIError(str(exc)) from exc
    try:
        info, msgs = load_recording(args.file)
        sel = select(msgs, _csv(args.keys), start_s=args.start, end_s=args.end)
    except (RecordingError, ReplayError) as exc:
        raise CLIError(str(exc)) from exc
    if not sel.messages:
        raise CLIError(f"nothing to replay in {args.file} (keys {args.keys or 'all'}, from {args.start} s); "
                       f"skipped: {sel.skipped or 'none'}")  # fmt: skip
    spin_s = 0.0015
    if args.realtime:
        why = realtime()
        if why is None:
            spin_s = 0.0
        else:
            print(f"replay: cannot run real-time ({why}); sleeping then spinning instead", file=sys.stderr)
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    def say(m: str) -> None:
        print(m, file=sys.stderr, flush=True)

    span = (sel.messages[-1].log_ns - sel.messages[0].log_ns) / 1e9
    say(f"replay: {len(sel.messages)} messages over {span:.2f} s at rate {args.rate:g}"
        f"{' (looping)' if args.loop else ''}{'' if info.complete else ' (recording cut short)'}")  # fmt: skip
    try:
        with open_bus(get_settings().bus, wait_s=10.0) as bus:
            try:
                rep = Replayer(sel.messages, rate=args.rate, restamp=not args.no_restamp, robot=args.robot,
                               loop=args.loop, session=bus.session, spin_s=spin_s)  # fmt: skip
            except ReplayError as exc:
                raise CLIError(str(exc)) from exc
            stats = rep.run(stop)
    except BusError as exc:
        raise CLIError(str(exc)) from exc
    out = {**stats.summary(), "skipped": sel.skipped, "rate": args.rate, "file": args.file}
    print(json.dumps(out) if args.json else
          f"replay: sent {out['sent']} in {out['seconds']} s (late p99 {out['late_p99_ms']} ms)")  # fmt: skip
    return 0


# ---------------------------------------------------------------------- benchmarks
def _stderr(m: str) -> None:
    print(m, file=sys.stderr, flush=True)


def _bench(run: Callable[[], dict]) -> int:  # type: ignore[type-arg]
    """Run one recording benchmark (``run()`` → its result), print it with the load averages as JSON; a launch or
    benchmark failure is a CLI error."""
    from services.launcher import LaunchError
    from services.reliability.common import ReliabilityError, with_load

    try:
        res = with_load(run())
    except (LaunchError, ReliabilityError) as exc:
        raise CLIError(str(exc)) from exc
    print(json.dumps(res))
    return 0


def bench_record(args: argparse.Namespace) -> int:
    from services.reliability.recording import bus_throughput, writer_throughput

    return _bench(lambda: {"in_process": writer_throughput(args.messages),
                           "through_bus": bus_throughput(seconds=args.seconds, rate=args.rate, nice=args.nice,
                                                         say=_stderr)})  # fmt: skip


def bench_record_loop(args: argparse.Namespace) -> int:
    from services.reliability.recording import loop_with_and_without_recorder

    return _bench(lambda: loop_with_and_without_recorder(seconds=args.seconds, rounds=args.rounds, rate_hz=args.rate,
                                                         say=_stderr))  # fmt: skip


def bench_replay(args: argparse.Namespace) -> int:
    from services.reliability.recording import replay_timing

    return _bench(lambda: replay_timing(seconds=args.seconds, realtime=args.realtime, floor=not args.no_floor,
                                       rounds=args.rounds, say=_stderr))
