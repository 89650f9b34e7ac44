"""The client's side of the HTTP API's long calls, as a user's script makes them (the demo and the benchmarks
use it): a behavioural-map build started and waited for."""

from __future__ import annotations

import time
from typing import Any

#: the states a build job ends in (``GET /maps/{id}/behavioural-maps/jobs/{job}``)
FINAL_STATES = ("done", "failed", "cancelled")


def build_behavioural_map(client: Any, map_id: str, *, timeout_s: float = 600.0, poll_s: float = 0.2,
                          body: dict[str, Any] | None = None) -> dict[str, Any]:  # fmt: skip
    """``POST /maps/{map_id}/behavioural-maps`` on ``client`` (an ``httpx.Client`` with the API's base URL and
    token) and its job polled until it ends: the job as last read (``state`` done, failed or cancelled), or
    ``{"state": "timeout"}`` after ``timeout_s``, or ``{"state": "refused", "status_code", "detail"}`` when the
    API does not take the build (not 202). ``body``: the build's parameters (default one worker). httpx errors are
    the caller's."""
    r = client.post(f"/maps/{map_id}/behavioural-maps", json=body if body is not None else {"workers": 1})
    if r.status_code != 202:
        return {"state": "refused", "status_code": r.status_code, "detail": r.text[:200]}
    job, deadline = r.json()["id"], time.monotonic() + timeout_s
    while True:
        j = client.get(f"/maps/{map_id}/behavioural-maps/jobs/{job}").json()
        if j.get("state") in FINAL_STATES:
            return j
        if time.monotonic() > deadline:
            return {**j, "state": "timeout"}
        time.sleep(poll_s)
