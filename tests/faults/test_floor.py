"""The raw-zenoh floor of ``humanav bench loop`` (services/reliability/floor.py): three plain zenoh processes
relay every payload round the chain, in either topology. The figures are ``humanav bench loop --json``
(``floor``), never asserted here."""

from __future__ import annotations

import pytest

from services.reliability.loop import _stats, raw_floor


@pytest.mark.integration
@pytest.mark.slow  # starts a router and three processes
@pytest.mark.parametrize("topology", ["router", "peer"])
def test_raw_chain_answers_every_payload_it_sends(topology: str) -> None:
    res = raw_floor(topology=topology, seconds=0.5, rate_hz=40.0)
    assert res["sent"] == 20
    assert len(res["latencies_ms"]) + res["dropped"] == res["sent"]
    assert len(res["latencies_ms"]) >= 15  # DROP congestion control may shed a few on a loaded machine, not most
    assert all(x > 0 for x in res["latencies_ms"])


def test_stats_of_no_samples_and_of_some():
    assert _stats([]) == {"p50_ms": None, "p99_ms": None, "max_ms": None}
    s = _stats([1.0, 2.0, 3.0])
    assert s["p50_ms"] == 2.0 and s["max_ms"] == 3.0 and 2.9 < s["p99_ms"] <= 3.0
