"""services/api/client.py: a behavioural-map build started and waited for, as the demo and the benchmarks do."""

from __future__ import annotations

import pytest

from services.api.client import build_behavioural_map
from tests.api.conftest import AUTH


@pytest.mark.slow  # a build job process
def test_a_build_is_waited_for_until_done_and_its_map_made_active(client):
    client.headers.update(AUTH)
    j = build_behavioural_map(client, "cross", body={"seed": 15}, poll_s=0.05)
    assert j["state"] == "done", j
    assert client.get("/maps/cross").json()["active_bmap_id"] == j["artefact_id"]


def test_a_build_the_api_refuses_says_so_with_its_status(client):
    client.headers.update(AUTH)
    j = build_behavioural_map(client, "no-such-map")
    assert j["state"] == "refused" and j["status_code"] == 404


@pytest.mark.slow  # a build job process
def test_a_build_longer_than_the_timeout_ends_in_timeout(client):
    client.headers.update(AUTH)
    j = build_behavioural_map(client, "cross", body={"seed": 600}, timeout_s=0.3, poll_s=0.05)  # a 60 s build
    assert j["state"] == "timeout" and j["id"]
    assert client.delete(f"/maps/cross/behavioural-maps/jobs/{j['id']}").json()["state"] == "cancelled"
