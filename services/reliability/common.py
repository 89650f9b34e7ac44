"""What the reliability runs share: their error, the online services (derived from services.registry), the
environment of a throw-away API process, the load averages beside a timing."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from services.registry import DEFAULT_SERVICES


class ReliabilityError(RuntimeError):
    """A reliability run could not be carried out (stack did not start, mission never guided…)."""


# the processes of the guidance loop: every registered service but the HTTP API and the optional ones, in start order
ONLINE: tuple[str, ...] = tuple(s.name for s in DEFAULT_SERVICES if s.name != "api")


def with_load(res: dict[str, Any]) -> dict[str, Any]:
    """The machine's load averages next to a timing result (a shared 2-core machine: say how busy it was)."""
    import os

    return {**res, "load_avg": [round(v, 2) for v in os.getloadavg()], "cpus": os.cpu_count()}


def api_env(tmp: Path, token: str = "reliability-token") -> tuple[dict[str, str], int, str]:
    """Environment, port and token of an API process on a free port with its data under ``tmp`` (any pose age)."""
    from services.launcher import free_port

    port = free_port()
    return ({"HUMANAV_API__PORT": str(port), "HUMANAV_API__TOKEN": token, "HUMANAV_API__DATA_DIR": str(tmp / "api-data"),
             "HUMANAV_API__POSE_MAX_AGE_S": "0"}, port, token)  # fmt: skip
