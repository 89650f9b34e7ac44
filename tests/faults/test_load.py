"""Load and soak machinery: RSS sampling / growth, and the API under concurrent status and destination
requests (the 50-client / 30 s figure is ``humanav bench load --json``; the 10-minute soak is
``humanav bench soak --minutes 10 --json``, not in CI)."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest

from services.reliability.soak import RssSampler, rss_growth


def test_rss_growth_compares_minute_two_with_the_last_minute() -> None:
    flat = [(float(t), 100 * 2**20) for t in range(0, 300)]
    assert rss_growth(flat)["growth_pct"] == 0.0
    leak = [(float(t), int((100 + t / 10) * 2**20)) for t in range(0, 300)]
    g = rss_growth(leak)
    assert g["base_mb"] == pytest.approx(109.0, abs=0.1) and g["last_mb"] == pytest.approx(127.0, abs=0.1)
    assert g["growth_pct"] == pytest.approx(16.5, abs=0.2)
    assert rss_growth(flat[:50])["growth_pct"] is None  # no minute 2 yet
    assert rss_growth([])["growth_pct"] is None


@pytest.mark.slow  # starts processes
def test_rss_sampler_samples_every_named_process() -> None:
    p = subprocess.Popen([sys.executable, "-c", "import time; x = bytearray(30_000_000); time.sleep(30)"])
    try:
        s = RssSampler({"child": p.pid}, period_s=0.05).start()
        deadline = time.monotonic() + 10
        while len(s.samples.get("child", [])) < 3 and time.monotonic() < deadline:
            time.sleep(0.05)
        s.stop()
    finally:
        p.kill()
        p.wait()
    rows = s.samples["child"]
    assert len(rows) >= 3
    assert all(r > 0 for _, r in rows)
    assert [t for t, _ in rows] == sorted(t for t, _ in rows)


@pytest.mark.integration
@pytest.mark.slow
def test_api_under_concurrent_status_and_destination_requests(tmp_path) -> None:
    from services.reliability.load import run_load

    res = run_load(clients=12, seconds=6.0, destination_every=5, log_dir=tmp_path / "logs")
    assert res["destination_warmup"] == "ok"
    assert res["status"]["requests"] > 0 and res["destination"]["requests"] > 0
    assert res["errors"] == 0, res["error_examples"]
    assert res["api_alive"]
