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


def test_spacing_is_the_received_gaps_against_the_recorded_ones():
    from services.reliability.recording import _spacing, _spacing_samples

    log = {("a", i): i * 10_000_000 for i in range(50)}  # one key every 10 ms
    on_time = [(5_000_000 + t, "a") for (_k, _i), t in sorted(log.items(), key=lambda kv: kv[1])]
    s = _spacing([_spacing_samples(log, on_time)])
    assert s["received"] == 50 and s["spacing_error_max_ms"] == 0.0 and s["per_key_spacing_error_p99_ms"] == 0.0
    late = list(on_time)
    late[20] = (late[20][0] + 2_000_000, "a")  # one arrives 2 ms late: the gap before it +2, the one after −2
    s = _spacing([_spacing_samples(log, late)])
    assert s["spacing_error_max_ms"] == 2.0 and s["spacing_error_p50_ms"] == 0.0
    pooled = _spacing([_spacing_samples(log, on_time), _spacing_samples(log, late)])
    assert pooled["received"] == 100 and pooled["spacing_error_max_ms"] == 2.0


@pytest.mark.integration
@pytest.mark.slow  # a router, `humanav replay` and the plain publisher, one after the other
@pytest.mark.parametrize("realtime", [False, True])
def test_bench_replay_measures_the_replay_and_its_floor_through_the_same_router(realtime: bool, realtime_permitted: bool):
    from services.reliability.recording import replay_timing

    res = replay_timing(seconds=1.0, rounds=2, realtime=realtime)
    assert res["messages"] == 335 and res["received"] == res["floor"]["received"] == 2 * 335
    assert res["realtime"] is realtime and res["receiver_realtime"] is (realtime and realtime_permitted)
    assert res["floor"]["publisher_late_p99_ms"] is not None and res["replayer_late_p99_ms"] is not None
    assert set(res["p99_over_floor"]) == {"spacing_error_p99_ms", "per_key_spacing_error_p99_ms"}


