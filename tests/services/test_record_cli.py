"""``humanav record export|info|recover`` and ``humanav replay``: what they print, what they refuse."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
from mcap.reader import make_reader

from services.cli import main
from services.reliability.recording import synthetic_recording
from shared.bus.mcap_io import is_complete
from shared.bus.messages import Odometry


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    p = tmp_path_factory.mktemp("rec") / "synthetic.mcap"
    n = synthetic_recording(p, seconds=2.0)
    return p, n


def test_info_export_and_recover(recording, tmp_path, capsys):
    path, n = recording
    assert main(["record", "info", str(path), "--json"]) == 0
    info = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert info["messages"] == n and info["complete"] and info["channels"]["humanav/walker1/odometry"]["messages"] == 200
    assert main(["record", "info", str(path)]) == 0 and "complete" in capsys.readouterr().out
    out = tmp_path / "foxglove.mcap"
    assert main(["record", "export", str(path), "--json", str(out)]) == 0
    assert json.loads(capsys.readouterr().out)["messages"] == n
    with open(out, "rb") as f:
        encodings = {c.message_encoding for c in make_reader(f).get_summary().channels.values()}
    assert encodings == {"json"}
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[:-2000])
    assert main(["record", "info", str(cut)]) == 0 and "cut short" in capsys.readouterr().out
    assert main(["record", "recover", str(cut)]) == 0 and is_complete(cut)


@pytest.mark.parametrize("argv, says", [
    (["replay", "NOFILE.mcap"], "no such recording"),
    (["replay", "{rec}", "--keys", "odometry,steering"], "never replayed"),
    (["replay", "{rec}", "--robot", "bad/id"], "invalid robot id"),
    (["replay", "{rec}", "--keys", "nothing"], "nothing to replay"),
    (["replay", "{rec}", "--rate", "-2"], "rate"),
    (["record", "export", "NOFILE.mcap", "--json", "x.mcap"], "no such recording"),
])  # fmt: skip
def test_replay_and_export_refusals(recording, argv, says, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    argv = [a.replace("{rec}", str(recording[0])) for a in argv]
    assert main(argv) == 2
    assert says in capsys.readouterr().err


@pytest.mark.integration
def test_replay_as_fast_as_possible_for_another_robot(harness, recording):
    path, _n = recording
    got = harness.collect("humanav/walker2/odometry", Odometry, check_robot=False)
    out = subprocess.run([sys.executable, "-m", "services.cli", "replay", str(path), "--rate", "0", "--keys", "odometry",
                          "--robot", "walker2", "--json"], capture_output=True, text=True, timeout=120,
                         env={**os.environ, **harness.stack.env_for()})  # fmt: skip
    assert out.returncode == 0, out.stderr
    res = json.loads(out.stdout.strip().splitlines()[-1])
    assert res["sent"] == 200 and res["rate"] == 0
    got.wait_for(lambda m: m.seq == 199, timeout=10)
    assert [m.seq for m in got.messages] == list(range(200))  # lossless, in order
    assert all(m.robot_id == "walker2" for m in got.messages)
