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

    res = run_load(clients=12, seconds=6.0, destination_every=5, log_dir=tmp_path / "logs", floor=False)
    assert res["destination_warmup"] == "ok"
    assert res["status"]["requests"] > 0 and res["destination"]["requests"] > 0
    assert res["errors"] == 0, res["error_examples"]
    assert res["api_alive"]
    assert res["planner_warmup"]["planner"].startswith("ready") and res["first_destination_ms"] is not None


@pytest.mark.slow  # starts a server process
def test_load_clients_and_the_bare_floor() -> None:
    """Both clients (raw HTTP/1.1 keep-alive and httpx) measure the bare FastAPI floor without errors, spread over
    client processes; a status ≥ 400 counts as an error (a destination: the bare app has no such route, 404)."""
    from services.reliability.load import bare_floor

    for client, procs in (("raw", 1), ("httpx", 1), ("raw", 2)):
        r = bare_floor(clients=4, seconds=1.0, procs=procs, client=client)
        assert r["errors"] == 0, r["error_examples"]
        assert r["status"]["requests"] > 0 and r["rps"] > 0 and r["client_procs"] == procs and r["client"] == client


@pytest.mark.slow  # starts a server process
def test_load_counts_answers_over_400_as_errors() -> None:
    import subprocess

    import httpx

    from services.launcher import free_port
    from services.reliability.load import api_load

    port = free_port()
    proc = subprocess.Popen([sys.executable, "-c", f"from services.reliability.load import serve_bare; serve_bare({port})"])
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            try:
                httpx.get(f"http://127.0.0.1:{port}/robots/w/status", timeout=2)
                break
            except httpx.HTTPError:
                time.sleep(0.05)
        for client in ("raw", "httpx"):
            r = api_load(f"http://127.0.0.1:{port}", "t", clients=2, seconds=0.5, destination_every=2, client=client)
            assert r["destination"]["requests"] > 0 and r["errors"] == r["destination"]["requests"]
            assert any("destination 404" in e for e in r["error_examples"]), r["error_examples"]
    finally:
        proc.terminate()
        proc.wait(10)
