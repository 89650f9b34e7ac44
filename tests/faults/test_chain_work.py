"""``humanav bench chain``: the chain's own work in process — a real guiding step per sample, a floor beside it."""

from __future__ import annotations

import pytest

from services.reliability.chain_work import chain_work


def test_every_sample_goes_through_localiser_controller_and_decode_next_to_the_floor() -> None:
    res = chain_work(samples=20, gap_ms=1.0, warmup=5)
    assert res["samples"] == 20 and res["gap_ms"] == 1.0
    for label in ("spaced", "back_to_back"):
        r = res[label]
        for part in ("localiser", "controller", "bridge_decode", "total", "floor"):
            assert 0 < r[part]["p50_us"] <= r[part]["p99_us"], (label, part)
        assert r["total"]["p50_us"] >= max(r[p]["p50_us"] for p in ("localiser", "controller", "bridge_decode"))
        assert r["total_over_floor_p50"] == pytest.approx(r["total"]["p50_us"] / r["floor"]["p50_us"], abs=0.01)


def test_too_few_samples_are_refused() -> None:
    with pytest.raises(ValueError, match="samples"):
        chain_work(samples=3)
