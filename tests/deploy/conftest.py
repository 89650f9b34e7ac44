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

    def settings(self, user: str | None, password: str | None = None) -> BusSettings:
        pw = password if password is not None else self.passwords.get(user or "", None)
        return BusSettings(robot_id=ROBOT, connect=[self.endpoint], listen=[], user=user, password=pw)

    def session(
        self, user: str | None, password: str | None = None, wait_s: float = 0.0
    ) -> contextlib.AbstractContextManager[Bus]:
        return open_bus(self.settings(user, password), keys=self.keys, wait_s=wait_s)

    def service_env(self, user: str) -> dict[str, str]:
        return {"HUMANAV_BUS__USER": user, "HUMANAV_BUS__PASSWORD": self.passwords[user]}

    def wait_alive(self, names: list[str], timeout: float = 60.0, user: str = "ops") -> None:
        """:meth:`Stack.wait_alive`, logged in as ``user`` (default ``ops``, who may read liveliness)."""
        self.stack.wait_alive(names, timeout, user=user, password=self.passwords[user])


def start_secure_router(tmp_path: Path, config_name: str = "router-secure.json5") -> SecureRouter:
    env_file, users_file = tmp_path / ".env", tmp_path / "users.txt"
    compose.write_secrets(env_file, users_file)
    pw = {u: p for u, _, p in (ln.partition(":") for ln in users_file.read_text().splitlines())}
    cfg = router_config_copy(
        REPO_ROOT / "deploy" / "zenoh" / config_name,
        tmp_path / config_name,
        **{"transport/auth/usrpwd/dictionary_file": str(users_file)},
    )
    stack = Stack(router_config=cfg, log_dir=tmp_path / "logs", env={"HUMANAV_LOG_LEVEL": "INFO"})
    stack.start_router()
    return SecureRouter(stack=stack, passwords=pw, env_file=env_file)


@pytest.fixture
def secure_router(tmp_path: Path) -> Iterator[SecureRouter]:
    r = start_secure_router(tmp_path)
    try:
        with r.session("ops", wait_s=20.0):  # router accepting authenticated sessions
            pass
        yield r
    finally:
        r.stack.stop_all()
