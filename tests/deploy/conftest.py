"""Fixtures for the deployment tests: a router started from the committed secure config."""

from __future__ import annotations

import contextlib
import json
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import json5
import pytest

from services import compose
from services.launcher import Stack
from shared.bus.keys import Keys
from shared.bus.session import Bus, open_bus
from shared.settings import REPO_ROOT, BusSettings

ROBOT = "walker1"


def router_config_copy(src: Path, dst: Path, **replace: Any) -> Path:
    """The committed router json5 with file paths pointed into tmp_path (same rules otherwise)."""
    data = json5.loads(src.read_text(encoding="utf-8"))
    for path, value in replace.items():
        node = data
        parts = path.split("/")
        for p in parts[:-1]:
            node = node[p]
        assert parts[-1] in node, f"{src} has no {path}"
        node[parts[-1]] = value
    dst.write_text(json.dumps(data, indent=1), encoding="utf-8")
    return dst


@dataclass
class SecureRouter:
    stack: Stack
    passwords: dict[str, str]
    env_file: Path
    keys: Keys = field(default_factory=lambda: Keys(ROBOT))

    @property
    def endpoint(self) -> str:
        return self.stack.endpoint

    #: peer topology: the dictionary of the control-chain peers (their users only, see peer_users_file)
    peer_users: Path | None = None

    def settings(self, user: str | None, password: str | None = None, *, mode: str = "client",
                 connect: list[str] | None = None) -> BusSettings:  # fmt: skip
        pw = password if password is not None else self.passwords.get(user or "", None)
        peer_users = str(self.peer_users) if mode == "peer" and self.peer_users is not None else None
        return BusSettings(robot_id=ROBOT, connect=connect or [self.endpoint], listen=[], user=user, password=pw,
                           mode=mode, peer_users_file=peer_users)  # fmt: skip

    def session(
        self, user: str | None, password: str | None = None, wait_s: float = 0.0, *, mode: str = "client",
        connect: list[str] | None = None,
    ) -> contextlib.AbstractContextManager[Bus]:
        """A session as ``user``: a client of the router, or (``mode="peer"``) a peer that links directly to the
        chain peers the router gossips (``connect``: straight to one peer's endpoint instead of the router)."""
        return open_bus(self.settings(user, password, mode=mode, connect=connect), keys=self.keys, wait_s=wait_s)

    def service_env(self, user: str) -> dict[str, str]:
        env = {"HUMANAV_BUS__USER": user, "HUMANAV_BUS__PASSWORD": self.passwords[user]}
        if self.peer_users is not None:
            env["HUMANAV_BUS__PEER_USERS_FILE"] = str(self.peer_users)
        return env

    def wait_alive(self, names: list[str], timeout: float = 60.0, user: str = "ops") -> None:
        """:meth:`Stack.wait_alive`, logged in as ``user`` (default ``ops``, who may read liveliness)."""
        self.stack.wait_alive(names, timeout, user=user, password=self.passwords[user])


def start_secure_router(tmp_path: Path, config_name: str = "router-secure.json5", *,
                        topology: str = "router") -> SecureRouter:  # fmt: skip
    """The secure router; ``topology="peer"``: the control-chain services (bus.peer_services) the test starts
    are peers on their own loopback port whose dictionary lists the chain's users only."""
    env_file, users_file = tmp_path / ".env", tmp_path / "users.txt"
    compose.write_secrets(env_file, users_file)
    pw = {u: p for u, _, p in (ln.partition(":") for ln in users_file.read_text().splitlines())}
    peer_users = None
    if topology == "peer":
        peer_users = tmp_path / "peer-users.txt"
        peer_users.write_text("".join(f"{u}:{pw[u]}\n" for u in BusSettings().peer_services))
    cfg = router_config_copy(
        REPO_ROOT / "deploy" / "zenoh" / config_name,
        tmp_path / config_name,
        **{"transport/auth/usrpwd/dictionary_file": str(users_file)},
    )
    stack = Stack(router_config=cfg, log_dir=tmp_path / "logs", env={"HUMANAV_LOG_LEVEL": "INFO"}, topology=topology)
    stack.start_router()
    return SecureRouter(stack=stack, passwords=pw, env_file=env_file, peer_users=peer_users)


@pytest.fixture(params=["router", "peer"])
def topology(request: pytest.FixtureRequest) -> str:
    """Both bus topologies (bus.topology): the tests that take it run against each."""
    return str(request.param)


@pytest.fixture
def secure_router(tmp_path: Path, request: pytest.FixtureRequest) -> Iterator[SecureRouter]:
    topology = request.getfixturevalue("topology") if "topology" in request.fixturenames else "router"
    r = start_secure_router(tmp_path, topology=topology)
    try:
        with r.session("ops", wait_s=20.0):  # router accepting authenticated sessions
            pass
        yield r
    finally:
        r.stack.stop_all()
