"""deploy/Dockerfile: nothing is built here (no Docker engine); check what can be checked
statically: COPY sources exist and are not excluded by .dockerignore, non-root user,
entrypoint ``humanav``, healthcheck ``humanav health``, torch pinned like pyproject.toml."""

from __future__ import annotations

import fnmatch
import re
import shlex
import tomllib

import pytest

from services import compose
from shared.settings import REPO_ROOT

DOCKERFILE = REPO_ROOT / "deploy" / "Dockerfile"
DOCKERIGNORE = REPO_ROOT / ".dockerignore"


def instructions(text: str) -> list[tuple[str, str]]:
    """(INSTRUCTION, arguments) with continuation lines joined and comments dropped."""
    out: list[tuple[str, str]] = []
    buf = ""
    for raw in text.splitlines():
        line = raw.strip()
        if not buf and (not line or line.startswith("#")):
            continue
        if line.startswith("#"):
            continue
        if line.endswith("\\"):
            buf += line[:-1] + " "
            continue
        buf += line
        word, _, rest = buf.partition(" ")
        out.append((word.upper(), rest.strip()))
        buf = ""
    return out


def ignored(rel: str, patterns: list[str]) -> bool:
    """Docker's .dockerignore semantics, enough for an allow-list: the last matching pattern
    (against the path or one of its parent directories) decides; ``!`` re-includes."""
    parts = rel.strip("/").split("/")
    candidates = ["/".join(parts[: i + 1]) for i in range(len(parts))]
    result = False
    for pat in patterns:
        neg = pat.startswith("!")
        p = pat[1:] if neg else pat
        p = p.strip("/")
        if any(fnmatch.fnmatchcase(c, p) or (p.startswith("**/") and fnmatch.fnmatchcase(c, p[3:])) for c in candidates):
            result = not neg
    return result


def _patterns() -> list[str]:
    return [ln.strip() for ln in DOCKERIGNORE.read_text().splitlines() if ln.strip() and not ln.startswith("#")]


def _stages() -> list[list[tuple[str, str]]]:
    stages: list[list[tuple[str, str]]] = []
    for ins in instructions(DOCKERFILE.read_text()):
        if ins[0] == "FROM":
            stages.append([])
        if stages:
            stages[-1].append(ins)
    return stages


def test_ignore_matcher_semantics():
    pats = ["*", "!shared/", "**/__pycache__"]
    assert ignored("tests/x.py", pats) and not ignored("shared/maps/model.py", pats)
    assert ignored("shared/__pycache__/a.pyc", pats)


def test_copy_sources_exist_and_reach_the_build_context():
    pats = _patterns()
    seen = 0
    for word, args in instructions(DOCKERFILE.read_text()):
        if word not in ("COPY", "ADD"):
            continue
        tokens = shlex.split(args)
        if any(t.startswith("--from") for t in tokens):
            continue
        srcs = [t for t in tokens if not t.startswith("--")][:-1]
        for src in srcs:
            seen += 1
            assert (REPO_ROOT / src).exists(), f"COPY source {src} does not exist"
            assert not ignored(src, pats), f"COPY source {src} is excluded by .dockerignore"
    assert seen >= 3
    for m in re.finditer(r"--mount=type=bind,source=([^,\s]+)", DOCKERFILE.read_text()):
        assert (REPO_ROOT / m.group(1)).exists()
    assert ignored(".venv/bin/python", pats) and ignored(".git/config", pats) and ignored("tests/conftest.py", pats)
    assert ignored("deploy/secrets/users.txt", pats) and ignored(".env", pats), "secrets must never enter the image"


def test_multi_stage_non_root_entrypoint_and_healthcheck():
    stages = _stages()
    assert len(stages) >= 2, "multi-stage build expected"
    final = stages[-1]
    users = [a for w, a in final if w == "USER"]
    assert users and users[-1].split(":")[0] not in ("root", "0")
    entry = [a for w, a in final if w == "ENTRYPOINT"]
    assert entry == ['["humanav"]']
    scripts = tomllib.loads((REPO_ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    assert scripts["humanav"] == "services.cli:main"
    hc = " ".join(a for w, a in final if w == "HEALTHCHECK")
    assert "humanav health" in hc
    workdir = [a for w, a in final if w == "WORKDIR"][-1]
    assert compose.MODELS_DIR == f"{workdir}/models", "compose mounts the models where the image keeps them"
    text = DOCKERFILE.read_text()
    assert "COPY --from=build /opt/venv /opt/venv" in text


def test_torch_is_the_cpu_build_of_the_pinned_version():
    deps = tomllib.loads((REPO_ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    torch_pin = next(d for d in deps if d.startswith("torch")).split("==")[1]
    text = DOCKERFILE.read_text()
    m = re.search(r"ARG TORCH_VERSION=(\S+)", text)
    assert m and m.group(1) == torch_pin
    assert 'pip install "torch==${TORCH_VERSION}" --index-url https://download.pytorch.org/whl/cpu' in text


@pytest.mark.parametrize("script", ["deploy/certs/gen-certs.sh"])
def test_cert_script_lists_every_service(script: str):
    text = (REPO_ROOT / script).read_text()
    m = re.search(r"DEFAULT_SERVICES=\(([^)]*)\)", text)
    assert m and m.group(1).split() == compose.acl_users()
