"""compose.yaml and the other generated deployment files: generated from the registry,
valid against the Compose Specification and ``docker-compose config``, secure defaults."""

from __future__ import annotations

import os
import re
import shutil
import stat
import subprocess
import tomllib
from pathlib import Path

import json5
import pytest
import yaml

from services import compose
from services.cli import main as cli_main
from services.registry import SERVICES
from shared.settings import REPO_ROOT

COMPOSE = REPO_ROOT / "compose.yaml"
SPEC = REPO_ROOT.parent / "shared" / "data" / "compose" / "compose-spec.json"
OVERRIDES = [REPO_ROOT / "deploy" / "compose.hardware.yaml", REPO_ROOT / "deploy" / "compose.mtls.yaml",
             REPO_ROOT / "deploy" / "compose.local.yaml"]
_PORT = re.compile(r"^\$\{(HUMANAV_\w+_PUBLISH):-127\.0\.0\.1\}:\$\{(HUMANAV_\w+_PORT):-(\d+)\}:(\d+)$")


def _compose() -> dict:
    return yaml.safe_load(COMPOSE.read_text())


def test_committed_files_equal_the_generated_ones():
    assert compose.stale_files() == [], "run `humanav compose` and commit the result"
    assert COMPOSE.read_text() == compose.render_compose()


def test_compose_check_cli(tmp_path: Path, capsys):
    assert cli_main(["compose", "--check"]) == 0
    out = tmp_path / "compose.yaml"
    assert cli_main(["compose", "--out", str(out)]) == 0
    assert out.read_text() == COMPOSE.read_text()
    assert cli_main(["compose", "--check", "--out", str(out)]) == 0
    out.write_text(out.read_text().replace("unless-stopped", "always", 1))
    assert cli_main(["compose", "--check", "--out", str(out)]) == 1
    assert "differs" in capsys.readouterr().out


def test_every_registry_service_is_a_container():
    services = _compose()["services"]
    assert list(services) == ["zenoh"] + [s.name for s in SERVICES]
    for spec in SERVICES:
        svc = services[spec.name]
        env = svc["environment"]
        assert svc["command"] == ["run", spec.name]
        assert svc["healthcheck"]["test"] == ["CMD", "humanav", "health", spec.name]
        assert svc["restart"] == "unless-stopped"
        assert env["HUMANAV_BUS__MODE"] == "client"
        assert env["HUMANAV_BUS__CONNECT"] == '["tcp/zenoh:7447"]'
        assert env["HUMANAV_BUS__USER"] == spec.name
        assert env["HUMANAV_BUS__PASSWORD"].startswith("${" + compose.password_var(spec.name) + ":?")
        assert any(v.endswith(":/data") for v in svc["volumes"]) and any(":/app/models" in v for v in svc["volumes"])
        assert svc["depends_on"] == {"zenoh": {"condition": "service_started"}}
    assert services["motor-bridge"]["environment"]["HUMANAV_MOTOR__DRIVER"] == "${HUMANAV_MOTOR__DRIVER:-sim}"


def test_router_is_pinned_to_the_python_package_version_and_published_on_loopback():
    pin = next(d for d in tomllib.loads((REPO_ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
               if d.startswith("eclipse-zenoh"))  # fmt: skip
    version = pin.split("==")[1]
    router = _compose()["services"]["zenoh"]
    assert router["image"] == f"eclipse/zenoh:{version}" == compose.router_image()
    cmd = router["command"]
    cfg = cmd[cmd.index("-c") + 1]
    assert cfg.startswith("/etc/zenoh/") and (REPO_ROOT / "deploy" / "zenoh" / Path(cfg).name).is_file()
    assert "./deploy/zenoh:/etc/zenoh:ro" in router["volumes"]
    assert cmd[cmd.index("-l") + 1] == "tcp/0.0.0.0:7447"  # the compose network, inside the container
    data = json5.loads((REPO_ROOT / "deploy" / "zenoh" / Path(cfg).name).read_text())
    assert data["scouting"]["multicast"]["enabled"] is False
    assert data["listen"]["endpoints"] == ["tcp/127.0.0.1:7447"]  # the file itself stays loopback-only
    assert data["transport"]["auth"]["usrpwd"]["dictionary_file"] == compose.USERS_FILE_IN_ROUTER


def test_local_override_runs_the_same_router_config_from_the_humanav_image():
    """deploy/compose.local.yaml (no eclipse/zenoh pull): ``humanav router`` with the file, listen endpoint,
    volumes, users secret, port and restart policy of compose.yaml; only image, command, user, health differ."""
    base = _compose()["services"]["zenoh"]
    local = yaml.safe_load((REPO_ROOT / "deploy" / "compose.local.yaml").read_text())["services"]
    assert list(local) == ["zenoh"]
    router = local["zenoh"]
    assert set(router) == {"image", "command", "user", "environment", "healthcheck"}
    assert router["image"] == compose.IMAGE == _compose()["services"]["controller"]["image"]
    bcmd, lcmd = base["command"], router["command"]
    assert lcmd[0] == "router"
    assert lcmd[lcmd.index("--config") + 1] == bcmd[bcmd.index("-c") + 1] == "/etc/zenoh/router-secure.json5"
    assert lcmd[lcmd.index("--listen") + 1] == bcmd[bcmd.index("-l") + 1]
    env = router["environment"]
    assert env["HUMANAV_BUS__USER"] == "ops" and env["HUMANAV_BUS__CONNECT"] == '["tcp/127.0.0.1:7447"]'
    assert router["healthcheck"]["test"] == ["CMD", "humanav", "health", "router"]


def test_every_published_port_binds_loopback_by_default():
    """``${X_PUBLISH:-127.0.0.1}:${X_PORT:-N}:N``: loopback unless .env says otherwise; the host port movable
    (HUMANAV_API_PORT / HUMANAV_BUS_PORT, e.g. for a second stack on one machine)."""
    published = {}
    for name, svc in _compose()["services"].items():
        for p in svc.get("ports", []):
            m = _PORT.match(p)
            assert m, f"{name} publishes {p}: not ${{…_PUBLISH:-127.0.0.1}}:${{…_PORT:-N}}:N"
            assert m.group(3) == m.group(4)
            published[name] = m.groups()
    assert published == {"zenoh": ("HUMANAV_BUS_PUBLISH", "HUMANAV_BUS_PORT", "7447", "7447"),
                         "api": ("HUMANAV_API_PUBLISH", "HUMANAV_API_PORT", "8000", "8000")}


def test_no_secret_is_committed():
    ls = subprocess.run(["git", "ls-files", "deploy/secrets", "deploy/certs", ".env"], cwd=REPO_ROOT,
                        capture_output=True, text=True, check=False)  # fmt: skip
    if ls.returncode != 0:
        pytest.skip("not a git checkout")
    assert set(ls.stdout.split()) <= {"deploy/secrets/.gitignore", "deploy/certs/.gitignore", "deploy/certs/gen-certs.sh"}
    for f in [COMPOSE, *OVERRIDES]:
        for name, svc in (yaml.safe_load(f.read_text())["services"] or {}).items():
            for var in ("HUMANAV_BUS__PASSWORD", "HUMANAV_API__TOKEN"):
                value = (svc.get("environment") or {}).get(var)
                assert value is None or value == "" or value.startswith("${"), f"{f.name}: {name} {var} is a literal"
    assert not (REPO_ROOT / "deploy" / "zenoh" / "users.txt").exists()


# ---------------------------------------------------------------------- secrets
def test_secrets_generated_kept_and_rotated(tmp_path: Path):
    env, users = tmp_path / ".env", tmp_path / "secrets" / "users.txt"
    env.write_text("HUMANAV_BUS__ROBOT_ID=walker7\n# a comment\n")
    r1 = compose.write_secrets(env, users)
    lines = dict(ln.split(":", 1) for ln in users.read_text().splitlines())
    assert list(lines) == [s.name for s in SERVICES] + ["ops"]
    assert len(set(lines.values())) == len(lines) and all(len(p) >= 24 for p in lines.values())
    e1 = compose.read_env_file(env)
    assert e1["HUMANAV_BUS__ROBOT_ID"] == "walker7" and "# a comment" in env.read_text()
    assert all(e1[compose.password_var(u)] == p for u, p in lines.items())
    assert e1["HUMANAV_API_TOKEN"] not in ("", "change-me")
    for p in (env, users):
        assert stat.S_IMODE(p.stat().st_mode) == 0o600
    assert set(r1.created) == set(lines) | {"api-token"}
    compose.write_secrets(env, users)
    assert compose.read_env_file(env) == e1  # idempotent: passwords kept
    compose.write_secrets(env, users, rotate=["controller"])
    e3 = compose.read_env_file(env)
    changed = {k for k in e1 if e1[k] != e3[k]}
    assert changed == {"HUMANAV_PASSWORD_CONTROLLER"}
    assert users.read_text().count(e3["HUMANAV_PASSWORD_CONTROLLER"]) == 1
    with pytest.raises(compose.DeployError, match="nobody"):
        compose.write_secrets(env, users, rotate=["nobody"])


def test_secrets_cli(tmp_path: Path):
    env, users = tmp_path / "e.env", tmp_path / "u.txt"
    assert cli_main(["secrets", "--env-file", str(env), "--users-file", str(users)]) == 0
    assert cli_main(["secrets", "--env-file", str(env), "--users-file", str(users), "--rotate", "bogus"]) == 2
    assert users.is_file() and "HUMANAV_PASSWORD_API=" in env.read_text()


# ---------------------------------------------------------------------- validators
def test_compose_files_validate_against_the_compose_spec():
    if not SPEC.is_file():
        pytest.skip(f"{SPEC} (../shared reference kit) not present")
    import json

    import jsonschema

    schema = json.loads(SPEC.read_text())
    cls = jsonschema.Draft7Validator  # the file's $schema (draft-07, without '#')
    cls.check_schema(schema)
    for f in [COMPOSE, *OVERRIDES]:
        errors = sorted(cls(schema).iter_errors(yaml.safe_load(f.read_text())), key=str)
        assert not errors, f"{f.name}: " + "; ".join(e.message for e in errors[:5])
    bad = yaml.safe_load(COMPOSE.read_text())
    bad["services"]["zenoh"]["restart"] = ["always"]
    assert list(cls(schema).iter_errors(bad)), "the schema check must be able to fail"


def _docker_compose(args: list[str], env_file: Path) -> subprocess.CompletedProcess[str]:
    exe = shutil.which("docker-compose")
    if exe is None:
        pytest.skip("docker-compose binary not installed (Debian package docker-compose; .ci/run installs it)")
    env = {k: v for k, v in os.environ.items() if not k.startswith("HUMANAV_")}
    return subprocess.run([exe, "--env-file", str(env_file), "--project-directory", str(REPO_ROOT), *args, "config"],
                          capture_output=True, text=True, timeout=60, env=env, cwd=REPO_ROOT)  # fmt: skip


def test_docker_compose_config_accepts_the_files(tmp_path: Path):
    env = tmp_path / ".env"
    compose.write_secrets(env, tmp_path / "users.txt")
    out = _docker_compose(["-f", str(COMPOSE)], env)
    assert out.returncode == 0, out.stderr
    resolved = yaml.safe_load(out.stdout)
    pw = compose.read_env_file(env)
    assert resolved["services"]["controller"]["environment"]["HUMANAV_BUS__PASSWORD"] == pw["HUMANAV_PASSWORD_CONTROLLER"]
    assert resolved["services"]["motor-bridge"]["environment"]["HUMANAV_MOTOR__DRIVER"] == "sim"
    with_overrides = _docker_compose(["-f", str(COMPOSE)] + [a for f in OVERRIDES for a in ("-f", str(f))], env)
    assert with_overrides.returncode == 0, with_overrides.stderr
    hw = yaml.safe_load(with_overrides.stdout)["services"]["motor-bridge"]
    assert hw["environment"]["HUMANAV_MOTOR__DRIVER"] == "hardware"
    assert any("/dev/ttyUSB0" in str(d) for d in hw["devices"])
    # the router from the humanav image: same mounted json5 and users secret as eclipse/zenoh
    local = _docker_compose(["-f", str(COMPOSE), "-f", str(REPO_ROOT / "deploy" / "compose.local.yaml")], env)
    assert local.returncode == 0, local.stderr
    router = yaml.safe_load(local.stdout)["services"]["zenoh"]
    assert router["image"] == "humanav:latest" and router["command"][0] == "router"
    assert router["environment"]["HUMANAV_BUS__PASSWORD"] == pw["HUMANAV_PASSWORD_OPS"]
    assert router["healthcheck"]["test"] == ["CMD", "humanav", "health", "router"]
    assert [s["source"] if isinstance(s, dict) else s for s in router["secrets"]] == ["zenoh-users"]
    assert any(str(v).endswith("/etc/zenoh:ro") or (isinstance(v, dict) and v.get("target") == "/etc/zenoh")
               for v in router["volumes"])  # fmt: skip
    ports = router["ports"]
    assert len(ports) == 1, ports


def test_docker_compose_config_refuses_without_secrets(tmp_path: Path):
    empty = tmp_path / "empty.env"
    empty.write_text("")
    out = _docker_compose(["-f", str(COMPOSE)], empty)
    assert out.returncode != 0
    assert "humanav secrets" in out.stderr
