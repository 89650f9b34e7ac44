"""Bus security: user/password authentication and the ACL generated from shared.bus.keys.

Unit part: the generated ``access_control`` section. Integration part: a router started
from the committed deploy/zenoh/router-secure.json5 (dictionary file pointed at passwords
generated in tmp_path), real client sessions per user, and the real motor bridge.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import threading
import time
from pathlib import Path

import json5
import pytest
import zenoh

from services import compose
from services.registry import SERVICES
from shared.bus.keys import Keys
from shared.bus.messages import MotorState, ServiceStatus, SteeringCommand, encode
from shared.bus.session import BusError
from shared.settings import REPO_ROOT
from tests.factories import wait_until

from .conftest import ROBOT, SecureRouter, router_config_copy

ACL_FILE = REPO_ROOT / "deploy" / "zenoh" / "router-secure.json5"


# ---------------------------------------------------------------------- unit: generated rules
def _acl() -> dict:
    return json5.loads(ACL_FILE.read_text())["access_control"]


def _allowed(acl: dict, message: str, key: str) -> set[str]:
    """Subjects with an explicit ingress allow of ``message`` whose rule names ``key`` exactly."""
    rules = {r["id"]: r for r in acl["rules"]}
    out = set()
    for pol in acl["policies"]:
        for rid in pol["rules"]:
            r = rules[rid]
            if message in r["messages"] and "ingress" in r["flows"] and r["permission"] == "allow" and key in r["key_exprs"]:
                out.update(pol["subjects"])
    return out


def test_default_deny_and_committed_rules_match_keys():
    acl = _acl()
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    assert acl == compose.acl_section()
    k = "humanav/*/"
    assert _allowed(acl, "put", k + "steering") == {"controller"}
    for topic in ("odometry", "wheels", "motor/state"):
        assert _allowed(acl, "put", k + topic) == {"motor-bridge"}
    for topic in ("mission", "mission/cancel"):
        assert _allowed(acl, "put", k + topic) == {"api"}
    assert _allowed(acl, "put", k + "obstacles") == {"perception"}
    for topic in ("scan", "sim/pedestrians"):
        assert _allowed(acl, "put", k + topic) == {"motor-bridge"}
    for s in SERVICES:
        assert _allowed(acl, "put", f"{k}heartbeat/{s.name}") == {s.name}
        assert _allowed(acl, "put", f"{k}status/{s.name}") == {s.name}
        assert _allowed(acl, "liveliness_token", f"{k}alive/{s.name}") == {s.name}
    assert _allowed(acl, "declare_queryable", k + "classify") == {"classifier"}
    # every service (and ops) may subscribe to everything of the robot
    assert _allowed(acl, "declare_subscriber", k + "**") == {s.name for s in SERVICES} | {"ops"}
    # nobody may put anything else: every put key belongs to exactly one subject
    rules = {r["id"]: r for r in acl["rules"]}
    put_keys = [e for r in rules.values() if "put" in r["messages"] and "ingress" in r["flows"] for e in r["key_exprs"]]
    assert len(put_keys) == len(set(put_keys))
    assert k + "**" not in put_keys and put_keys.count(k + "obstacles") == 1


def test_pinned_robot_id_and_mtls_subjects():
    acl = compose.acl_section("walker2")
    assert all(e.startswith("humanav/walker2/") for r in acl["rules"] for e in r["key_exprs"])
    m = compose.acl_section(subject_field="cert_common_names")
    assert all("cert_common_names" in s and "usernames" not in s for s in m["subjects"])


def test_tables_cover_every_topic_and_agree_with_keys_docstring():
    compose.check_tables()
    keys = Keys("ROBOT")
    import shared.bus.keys as keys_mod

    names = {s.name for s in SERVICES}
    for topic, _model, publisher in re.findall(r"^\| ``([^`]+)``[^|]*\| (\S+) \| ([^|]+) \|$", keys_mod.__doc__ or "", re.M):
        owner = publisher.split()[0]
        if owner not in names:
            continue
        attrs = compose.PUBLISHES.get(owner, ()) + compose.QUERYABLES.get(owner, ())
        exprs = {getattr(keys, a) for a in attrs}
        assert f"humanav/ROBOT/{topic}" in exprs, f"keys.py says {owner} publishes {topic}; services/compose.py disagrees"


def test_acl_command_prints_the_committed_rules(tmp_path, capsys):
    from services.cli import main as cli_main

    cfg, note = compose.acl_router_config()
    assert cfg == compose.router_config() and note.startswith("user/password")
    cfg, note = compose.acl_router_config("walker2", mtls=True, users_file="/ignored", listen=["tls/0.0.0.0:7447"])
    assert cfg == compose.mtls_router_config("walker2", listen=["tls/0.0.0.0:7447"]) and note.startswith("mutual TLS")
    assert compose.acl_router_config("walker2", users_file="/u")[0]["transport"]["auth"]["usrpwd"]["dictionary_file"] == "/u"
    with pytest.raises(compose.DeployError, match="invalid robot id"):
        compose.acl_router_config("bad/id")
    out = tmp_path / "r.json5"
    assert cli_main(["acl", "--out", str(out)]) == 0
    assert json5.loads(out.read_text())["access_control"] == _acl()
    assert cli_main(["acl", "--robot-id", "bad/id"]) == 2
    assert "invalid robot id 'bad/id'" in capsys.readouterr().err


def test_check_tables_rejects_a_second_publisher(monkeypatch):
    monkeypatch.setitem(compose.PUBLISHES, "classifier", ("confidence", "steering"))
    with pytest.raises(compose.DeployError, match="steering"):
        compose.check_tables()


# ---------------------------------------------------------------------- integration


def _put_until_seen(session, key: str, payload: bytes, got: list[bytes], timeout: float = 10.0) -> None:
    deadline = time.monotonic() + timeout
    while payload not in got:
        assert time.monotonic() < deadline, f"{payload!r} never arrived on {key}"
        session.put(key, payload)
        time.sleep(0.05)


def _collect_raw(bus, key: str) -> list[bytes]:
    got: list[bytes] = []
    bus.session.declare_subscriber(key, lambda s: got.append(s.payload.to_bytes()))
    return got


def _peers(bus) -> int:
    return len(list(bus.session.info.peers_zid()))


@pytest.mark.integration
@pytest.mark.slow
def test_unauthenticated_and_wrong_password_are_refused(secure_router: SecureRouter, topology: str):
    wrong = ((None, None), ("controller", "wrong"), ("nobody", "x"), ("controller", secure_router.passwords["classifier"]))
    for user, pw in wrong:
        with pytest.raises(BusError), secure_router.session(user, pw):
            pass
    with secure_router.session("controller") as bus:  # the right password works
        assert bus.alive(timeout=0.5) is not None
    if topology == "router":
        return
    # peer topology: the motor bridge is a peer on its own port; a direct link to it needs a chain user's password
    r = secure_router
    r.stack.start_service("motor-bridge", extra_env={**r.service_env("motor-bridge"), "HUMANAV_MOTOR__DRIVER": "null"})
    r.wait_alive(["motor-bridge"])
    direct = [r.stack.peer_endpoints["motor-bridge"]]
    for user, pw in (*wrong, ("classifier", None), ("ops", None)):  # ops / classifier: right password, not a chain user
        with r.session(user, pw, mode="peer", connect=direct) as bus:
            assert not wait_until(lambda b=bus: _peers(b) > 0, timeout=1.0), f"{user} linked to the motor bridge"
    with r.session("controller", mode="peer", connect=direct) as bus:  # a chain user links (the check can fail)
        assert wait_until(lambda: _peers(bus) == 1, timeout=10)


@pytest.mark.integration
@pytest.mark.slow
@pytest.mark.parametrize(
    "topic,owner,intruder",
    [("steering", "controller", "classifier"), ("odometry", "motor-bridge", "controller"),
     ("motor_state", "motor-bridge", "localiser"), ("mission", "api", "controller"),
     ("mission_cancel", "api", "classifier"), ("heartbeat:controller", "controller", "classifier"),
     ("obstacles", "perception", "api")],
)  # fmt: skip
def test_only_the_owner_may_put(secure_router: SecureRouter, topic: str, owner: str, intruder: str):
    k = secure_router.keys
    key = k.heartbeat(topic.split(":")[1]) if ":" in topic else getattr(k, topic)
    with secure_router.session("ops") as ops, secure_router.session(owner) as good, secure_router.session(intruder) as bad:
        got = _collect_raw(ops, key)
        _put_until_seen(good.session, key, b"owner-1", got)  # the route exists now
        for i in range(5):
            bad.session.put(key, b"intruder%d" % i)
        _put_until_seen(good.session, key, b"owner", got)  # sent after the intruder's puts
    assert b"owner" in got
    assert not [g for g in got if g.startswith(b"intruder")], f"{intruder} could put {key}"


@pytest.mark.integration
@pytest.mark.slow
def test_a_service_cannot_declare_another_services_liveliness(secure_router: SecureRouter):
    k = secure_router.keys
    with secure_router.session("ops") as ops, secure_router.session("classifier") as cls:
        tokens = [cls.session.liveliness().declare_token(k.alive(n)) for n in ("controller", "classifier")]
        wait_until(lambda: k.alive("classifier") in ops.alive(timeout=0.3), timeout=5)
        alive = ops.alive(timeout=0.5)
        del tokens
    assert k.alive("classifier") in alive
    assert k.alive("controller") not in alive


@pytest.mark.integration
@pytest.mark.slow
def test_motor_bridge_accepts_steering_from_controller_only(secure_router: SecureRouter, topology: str):
    """Peer topology: the motor bridge is a peer, the controller and the intruder sessions are peers too; the
    controller's commands take the direct link, the intruder's link is refused (not a chain user), its
    commands go through the router, whose ACL drops them."""
    r = secure_router
    mode = "peer" if topology == "peer" else "client"
    r.stack.start_service(
        "motor-bridge",
        extra_env={**r.service_env("motor-bridge"), "HUMANAV_MOTOR__DRIVER": "null", "HUMANAV_BUS__STATUS_PERIOD_S": "0.1"},
    )
    k = r.keys
    statuses: list[ServiceStatus] = []
    lock = threading.Lock()

    def on_status(m: ServiceStatus) -> None:
        with lock:
            statuses.append(m)

    def status_after(t: float, timeout: float = 10.0) -> ServiceStatus:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with lock:
                late = [s for s in statuses if s.stamp_s > t]
            if late:
                return late[-1]
            time.sleep(0.02)
        raise AssertionError("no motor-bridge status")

    def cmd(seq: int) -> bytes:
        return encode(SteeringCommand(robot_id=ROBOT, seq=seq, torque_left_nm=0.5, torque_right_nm=-0.5, mode="guiding"))

    states: list[MotorState] = []
    with r.session("ops") as ops, r.session("classifier", mode=mode) as cls, r.session("controller", mode=mode) as ctl:
        ops.subscribe(k.status("motor-bridge"), ServiceStatus, on_status)
        ops.subscribe(k.motor_state, MotorState, states.append)
        r.wait_alive(["motor-bridge"])
        if topology == "peer":
            assert wait_until(lambda: _peers(ctl) == 1, timeout=10), "the controller never linked to the motor bridge"
        sent_by_controller = 0

        def controller_until_accepted(seq: int) -> None:
            nonlocal sent_by_controller
            deadline = time.monotonic() + 10
            while not any(m.last_command_seq == seq for m in list(states)):
                assert time.monotonic() < deadline, f"controller command {seq} never accepted"
                ctl.session.put(k.steering, cmd(seq))
                sent_by_controller += 1
                time.sleep(0.05)

        controller_until_accepted(1)  # the route to the motor bridge exists
        for seq in range(100, 110):  # the classifier's commands, newer sequence numbers
            cls.session.put(k.steering, cmd(seq))
            time.sleep(0.01)
        controller_until_accepted(2)  # sent after the classifier's: arrives, the others never did
        st = status_after(time.time())
        intruder_links = _peers(cls)
    if topology == "peer":
        assert intruder_links == 0 and st.info["bus.mode"] == "peer" and int(st.info["bus.peers"]) >= 1
    assert not [m for m in states if 100 <= m.last_command_seq < 110], "a classifier command reached the motor bridge"
    assert st.counters.get("accepted.steering", 0) >= 2
    assert st.counters.get("received.steering", 0) <= sent_by_controller  # nothing but the controller's
    assert r.stack.children["motor-bridge"].alive()


@pytest.mark.integration
@pytest.mark.slow
def test_an_obstacle_from_anyone_but_perception_never_reaches_the_controller(secure_router: SecureRouter, topology: str):
    """Peer topology: the controller is a peer; the classifier intruder is a peer too (its direct link is refused,
    and the router does not broker between peers: it is cut off from the chain). ``ops`` observes, so it stays a
    client. A chain user's credentials (the motor bridge's) would link directly and are not ACL-checked there: the
    trade-off in docs/topology.md, so that intruder stays a client (the router's ACL drops its obstacles)."""
    from shared.bus.messages import ControllerDiagnostics, DynamicObstacle

    r = secure_router
    mode = "peer" if topology == "peer" else "client"
    r.stack.start_service("controller", extra_env={**r.service_env("controller"), "HUMANAV_BUS__STATUS_PERIOD_S": "0.1"})
    k = r.keys
    statuses: list[ServiceStatus] = []
    diags: list[ControllerDiagnostics] = []
    with r.session("ops") as ops, r.session("perception") as per, r.session("classifier", mode=mode) as cls, \
            r.session("motor-bridge") as mb:  # fmt: skip
        ops.subscribe(k.status("controller"), ServiceStatus, statuses.append)
        r.wait_alive(["controller"])
        sent = 0

        def from_perception(oid: str) -> None:
            nonlocal sent
            deadline = time.monotonic() + 10
            while True:
                per.session.put(k.obstacles, encode(DynamicObstacle(robot_id=ROBOT, obstacle_id=oid, x_m=1.0, y_m=1.0,
                                                                    radius_m=0.3)))  # fmt: skip
                sent += 1
                time.sleep(0.05)
                if any(s.counters.get("obstacles.accepted", 0) >= 1 and s.stamp_s > t_mark for s in list(statuses)):
                    return
                assert time.monotonic() < deadline, "perception's obstacle never reached the controller"

        t_mark = time.time()
        from_perception("per-1")  # the route from perception to the controller exists
        for who in (cls, mb, ops):  # every other user, ops included: an intruder's obstacles
            for i in range(5):
                who.session.put(k.obstacles, encode(DynamicObstacle(robot_id=ROBOT, obstacle_id=f"intruder{i}", x_m=1.0,
                                                                    y_m=1.0, radius_m=0.3)))  # fmt: skip
        t_mark = time.time()
        before = sent
        from_perception("per-2")  # sent after the intruders': arrives, theirs never did
        ops.subscribe(k.controller_diag, ControllerDiagnostics, diags.append)
        assert wait_until(lambda: bool(diags), timeout=5)
        st = statuses[-1]
    # the controller received perception's messages only (each counted received and accepted; none rejected)
    assert st.counters.get("received.obstacles", 0) <= sent and before < sent
    assert st.counters.get("received.obstacles", 0) == st.counters.get("obstacles.accepted", 0)
    assert diags[-1].obstacles <= 2  # per-1 and per-2 at most: no intruder id was ever kept
    assert r.stack.children["controller"].alive()


# ---------------------------------------------------------------------- mTLS variant
@pytest.mark.integration
@pytest.mark.slow
def test_mtls_router_admits_by_certificate_and_applies_the_acl(tmp_path: Path):
    if shutil.which("openssl") is None or shutil.which("bash") is None:
        pytest.skip("openssl/bash not available to run deploy/certs/gen-certs.sh")
    certs = tmp_path / "certs"
    out = subprocess.run(["bash", str(REPO_ROOT / "deploy/certs/gen-certs.sh"), "-o", str(certs),
                          "controller", "classifier", "ops"],
                         capture_output=True, text=True, timeout=60)  # fmt: skip
    assert out.returncode == 0, out.stderr
    from services.launcher import free_port

    port = free_port()
    cfg = router_config_copy(
        REPO_ROOT / "deploy/zenoh/router-mtls.json5", tmp_path / "router-mtls.json5",
        **{"listen/endpoints": [f"tls/127.0.0.1:{port}"], "transport/link/tls/root_ca_certificate": str(certs / "ca.pem"),
           "transport/link/tls/listen_private_key": str(certs / "router.key"),
           "transport/link/tls/listen_certificate": str(certs / "router.pem")},
    )  # fmt: skip
    router = zenoh.open(zenoh.Config.from_file(str(cfg)))

    def client(name: str | None) -> zenoh.Session:
        c = json5.loads((REPO_ROOT / "deploy/zenoh/client-mtls.json5").read_text())
        c["connect"]["endpoints"] = [f"tls/localhost:{port}"]
        tls = c["transport"]["link"]["tls"]
        tls["root_ca_certificate"] = str(certs / "ca.pem")
        if name is None:
            del tls["connect_private_key"], tls["connect_certificate"]
            tls["enable_mtls"] = False
        else:
            tls["connect_private_key"] = str(certs / f"{name}.key")
            tls["connect_certificate"] = str(certs / f"{name}.pem")
        import json

        return zenoh.open(zenoh.Config.from_json5(json.dumps(c)))

    sessions: list[zenoh.Session] = []
    try:
        with pytest.raises(Exception, match="(?i)connect"):
            sessions.append(client(None))
        ops, ctl, cls = client("ops"), client("controller"), client("classifier")
        sessions += [ops, ctl, cls]
        key = Keys(ROBOT).steering
        got: list[bytes] = []
        ops.declare_subscriber(key, lambda s: got.append(s.payload.to_bytes()))
        _put_until_seen(ctl, key, b"owner-1", got)
        cls.put(key, b"intruder")
        _put_until_seen(ctl, key, b"owner", got)
        got = [g for g in got if g != b"owner-1"]
        assert got == [b"owner"]
    finally:
        for s in sessions:
            s.close()
        router.close()


# ---------------------------------------------------------------------- router to router
@pytest.mark.integration
@pytest.mark.slow
def test_router_to_router_peer_reads_but_cannot_steer(secure_router: SecureRouter, tmp_path: Path):
    """deploy/README.md §5: an off-board router logs in to the walker's router as ``ops``."""
    import json

    from services.launcher import free_port

    port = free_port()
    server_users = tmp_path / "server-users.txt"
    server_users.write_text("monitor:monitor-pw\n")
    server = zenoh.open(zenoh.Config.from_json5(json.dumps({
        "mode": "router", "listen": {"endpoints": [f"tcp/127.0.0.1:{port}"]},
        "connect": {"endpoints": [secure_router.endpoint]}, "scouting": {"multicast": {"enabled": False}},
        "transport": {"auth": {"usrpwd": {"user": "ops", "password": secure_router.passwords["ops"],
                                          "dictionary_file": str(server_users)}}},
    })))  # fmt: skip
    try:
        monitor = zenoh.open(zenoh.Config.from_json5(json.dumps({
            "mode": "client", "connect": {"endpoints": [f"tcp/127.0.0.1:{port}"]},
            "scouting": {"multicast": {"enabled": False}},
            "transport": {"auth": {"usrpwd": {"user": "monitor", "password": "monitor-pw"}}},
        })))  # fmt: skip
        key = secure_router.keys.steering
        seen: list[bytes] = []
        monitor.declare_subscriber(key, lambda s: seen.append(s.payload.to_bytes()))
        with secure_router.session("controller") as ctl, secure_router.session("motor-bridge") as mb:
            at_walker = _collect_raw(mb, key)
            deadline = time.monotonic() + 10
            while (b"ctl" not in seen or b"ctl" not in at_walker) and time.monotonic() < deadline:
                ctl.session.put(key, b"ctl")
                time.sleep(0.1)
            monitor.put(key, b"from-server")
            # a message that must never arrive: wait (bounded) for it, failing as soon as it does
            assert not wait_until(lambda: b"from-server" in at_walker, timeout=1.0)
        monitor.close()
    finally:
        server.close()
    assert b"ctl" in seen, "the server never saw the walker's steering"
    assert b"from-server" not in at_walker and b"ctl" in at_walker
