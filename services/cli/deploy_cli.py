"""Deployment commands: compose, acl, secrets (see services/compose.py, deploy/README.md)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from services.cli import CLIError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("compose",
                       help="generate compose.yaml (and the deploy/ overrides, router configs) from the service registry")
    p.add_argument("--check", action="store_true", help="exit 1 if a committed file differs from the generated one")
    p.add_argument("--out", default=None, help="write only the compose file, to this path ('-' = stdout)")
    p.set_defaults(func=cmd_compose)

    p = sub.add_parser("acl", help="print a router config with user/password auth and the ACL (json5)")
    p.add_argument("--robot-id", default="*", help="pin the rules to one robot id (default '*': any robot id)")
    p.add_argument("--mtls", action="store_true", help="the mutual-TLS variant (subjects by certificate common name)")
    p.add_argument("--users-file", default=None, help="dictionary file path as the router sees it")
    p.add_argument("--listen", action="append", default=None, help="listen endpoint (repeatable)")
    p.add_argument("--out", default="-", help="output file ('-' = stdout)")
    p.set_defaults(func=cmd_acl)

    p = sub.add_parser("secrets", help="create/rotate the bus passwords: deploy/secrets/users.txt and .env")
    p.add_argument("--env-file", default=None, help="compose environment file (default <repo>/.env)")
    p.add_argument("--users-file", default=None, help="router dictionary (default <repo>/deploy/secrets/users.txt)")
    p.add_argument("--rotate", action="append", default=[], metavar="USER",
                   help="new password for USER (repeatable; 'all' = every user, 'api-token' = the API token)")  # fmt: skip
    p.set_defaults(func=cmd_secrets)


def _write(out: str, text: str) -> None:
    if out == "-":
        sys.stdout.write(text)
    else:
        Path(out).write_text(text, encoding="utf-8")
        print(f"wrote {out}", file=sys.stderr)


def cmd_compose(args: argparse.Namespace) -> int:
    from services import compose

    try:
        if args.out:
            if args.check:
                if not compose.compose_file_current(Path(args.out)):
                    print(f"{args.out} differs from the generated compose file; run `humanav compose --out {args.out}`")
                    return 1
                return 0
            _write(args.out, compose.render_compose())
            return 0
        if args.check:
            stale = compose.stale_files()
            if stale:
                print("out of date (run `humanav compose`): " + ", ".join(stale))
                return 1
            print("deployment files up to date")
            return 0
        written = compose.write_generated()
        print("wrote " + ", ".join(written) if written else "deployment files already up to date")
        return 0
    except compose.DeployError as exc:
        raise CLIError(str(exc)) from exc


def cmd_acl(args: argparse.Namespace) -> int:
    from services import compose

    try:
        cfg, note = compose.acl_router_config(args.robot_id, mtls=args.mtls, users_file=args.users_file, listen=args.listen)
    except compose.DeployError as exc:
        raise CLIError(str(exc)) from exc
    _write(args.out, compose.render_json5(cfg, f"humanav {note} (humanav acl --robot-id {args.robot_id})"))
    return 0


def cmd_secrets(args: argparse.Namespace) -> int:
    from services import compose

    env_file = Path(args.env_file) if args.env_file else compose.DEFAULT_ENV_FILE
    users_file = Path(args.users_file) if args.users_file else compose.DEFAULT_USERS_FILE
    try:
        res = compose.write_secrets(env_file, users_file, rotate=args.rotate)
    except compose.DeployError as exc:
        raise CLIError(str(exc)) from exc
    print(f"{res.users_file}: {len(compose.acl_users())} users; {res.env_file}: passwords + API token")
    if res.created:
        print("new: " + ", ".join(res.created))
    if res.kept:
        print("kept: " + ", ".join(res.kept))
    if res.created:
        print("restart the stack to apply: docker compose up -d --force-recreate")
    return 0
