"""The independent check: on a fresh ``humanav up`` (the cross map: no floor markers, no initial pose), a
plain zenoh + msgpack client — no project code — sets the walker's pose on the bus, sends a destination over
HTTP, and sees the mission and the steering commands. ``humanav up`` says what to do first."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading

import pytest

from services.launcher import free_port

pytestmark = [pytest.mark.integration, pytest.mark.slow]

CLIENT = r'''
import json, sys, time, urllib.request
import msgpack, zenoh

endpoint, api, token = sys.argv[1:4]
conf = zenoh.Config()
conf.insert_json5("mode", '"client"')
conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
conf.insert_json5("listen/endpoints", "[]")
conf.insert_json5("scouting/multicast/enabled", "false")
session = zenoh.open(conf)
got = {"pose": [], "mission": [], "steering": []}
lock = __import__("threading").Lock()

def keep(name):
    def cb(sample):
        with lock:
            got[name].append(msgpack.unpackb(sample.payload.to_bytes()))
    return cb

subs = [session.declare_subscriber("humanav/walker1/" + k, keep(k)) for k in got]
out = {}
try:
    pub = session.declare_publisher("humanav/walker1/pose/initial")
    deadline = time.monotonic() + 60
    while not any(p.get("epoch", 0) >= 1 for p in list(got["pose"])):  # put until the localiser has taken it
        assert time.monotonic() < deadline, "the localiser never took the initial pose"
        pub.put(msgpack.packb({"schema": 1, "robot_id": "walker1", "stamp_s": time.time(), "x_m": 2.0, "y_m": 10.0,
                               "theta_rad": 0.0}))
        time.sleep(0.2)
    first = next(p for p in list(got["pose"]) if p.get("epoch", 0) >= 1)
    out["pose"] = [first["x_m"], first["y_m"], first["theta_rad"]]
    req = urllib.request.Request(api + "/robots/walker1/destination", data=json.dumps({"place": "east"}).encode(),
                                 headers={"Authorization": "Bearer " + token, "Content-Type": "application/json"},
                                 method="POST")
    with urllib.request.urlopen(req, timeout=60) as r:
        out["status"] = r.status
        mission_id = json.loads(r.read())["mission_id"]
    deadline = time.monotonic() + 60
    while True:
        with lock:
            missions = [m for m in got["mission"] if m.get("mission_id") == mission_id]
            steering = [c for c in got["steering"] if c.get("mission_id") == mission_id]
        if missions and any(c["mode"] == "guiding" for c in steering):
            break
        assert time.monotonic() < deadline, f"mission {len(missions)}, steering modes {sorted({c['mode'] for c in steering})}"
        time.sleep(0.1)
    out.update(mission_id=mission_id, mission_cells=len(missions[0]["cells"]), steering=len(steering),
               modes=sorted({c["mode"] for c in steering}))
finally:
    for s in subs:
        s.undeclare()
    session.close()
print(json.dumps(out))
'''


def test_a_plain_zenoh_client_starts_a_fresh_humanav_up_from_nothing(tmp_path):
    port, api_port, token = free_port(), free_port(), "independent-check"
    env = {**os.environ, "HUMANAV_API__PORT": str(api_port), "HUMANAV_API__TOKEN": token,
           "HUMANAV_API__DATA_DIR": str(tmp_path / "data"), "HUMANAV_LOG_LEVEL": "WARNING", "PYTHONUNBUFFERED": "1"}  # fmt: skip
    for k in [k for k in env if k.startswith("HUMANAV_") and k.split("__")[0] in ("HUMANAV_LOCALISER", "HUMANAV_MAPS",
                                                                                   "HUMANAV_SIM")]:  # fmt: skip
        env.pop(k)  # a fresh `humanav up`: the defaults (cross map, no initial pose)
    up = subprocess.Popen([sys.executable, "-m", "services.cli", "up", "--port", str(port), "--timeout", "120"],
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env, cwd=tmp_path)  # fmt: skip
    lines: list[str] = []
    ready = threading.Event()

    def read() -> None:
        assert up.stdout is not None
        for line in up.stdout:
            lines.append(line.rstrip("\n"))
            if line.startswith("  (any bus client"):
                ready.set()

    threading.Thread(target=read, daemon=True).start()
    try:
        assert ready.wait(180), "\n".join(lines[-40:])
        text = "\n".join(lines)
        assert "no floor markers" in text and "/robots/walker1/pose" in text and "Set pose" in text
        script = tmp_path / "client.py"
        script.write_text(CLIENT)
        out = subprocess.run([sys.executable, "-I", str(script), f"tcp/127.0.0.1:{port}", f"http://127.0.0.1:{api_port}",
                              token], capture_output=True, text=True, timeout=240, cwd=tmp_path)  # fmt: skip
        assert out.returncode == 0, out.stdout + out.stderr[-3000:] + "\n".join(lines[-40:])
        res = json.loads(out.stdout.strip().splitlines()[-1])
        # the walker's first pose is where the client put it (the straight-push simulator is already moving it east)
        assert res["status"] == 201 and abs(res["pose"][0] - 2.0) < 0.1 and abs(res["pose"][1] - 10.0) < 0.01
        assert res["mission_cells"] > 5
        assert "guiding" in res["modes"] and res["steering"] > 0
        print(res)  # what the plain client saw (pytest -s)
    finally:
        up.send_signal(signal.SIGTERM)
        try:
            up.wait(30)
        except subprocess.TimeoutExpired:
            up.kill()
            up.wait(10)
    assert up.returncode == 0, "\n".join(lines[-30:])
