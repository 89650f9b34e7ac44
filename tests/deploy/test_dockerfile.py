"""deploy/Dockerfile, statically (tests/deploy/test_docker.py builds and runs it): COPY sources exist
and are not excluded by .dockerignore, non-root user, entrypoint ``humanav``, healthcheck ``humanav
health``, torch pinned like pyproject.toml, production defaults of the build arguments, nothing that
needs a pulled frontend or BuildKit, nothing of the build in the runtime stage."""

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


def _args() -> dict[str, str]:
    """Build arguments and their defaults (ARG NAME=VALUE, quotes stripped)."""
    out = {}
    for word, rest in instructions(DOCKERFILE.read_text()):
        if word == "ARG":
            name, _, value = rest.partition("=")
            out[name] = value.strip('"')
    return out


def test_torch_is_the_cpu_build_of_the_pinned_version():
    deps = tomllib.loads((REPO_ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    torch_pin = next(d for d in deps if d.startswith("torch")).split("==")[1]
    text = DOCKERFILE.read_text()
    args = _args()
    assert args["TORCH_VERSION"] == torch_pin
    assert args["TORCH_SOURCE"] == "index" and args["TORCH_INDEX_URL"] == "https://download.pytorch.org/whl/cpu"
    assert 'pip install "torch==${TORCH_VERSION}" --index-url "${TORCH_INDEX_URL}"' in text
    # the offline source: only the CPU wheel of the pin, from deploy/wheels/ (allowed into the context, git-ignored)
    assert '--no-index --no-deps --find-links /wheels "torch==${TORCH_VERSION}+cpu"' in text
    assert not ignored(f"deploy/wheels/torch-{torch_pin}+cpu-cp311-cp311-manylinux_2_28_x86_64.whl", _patterns())
    assert (REPO_ROOT / "deploy" / "wheels" / ".gitignore").read_text().splitlines()[-2:] == ["*", "!.gitignore"]


def test_build_arguments_default_to_the_production_build():
    """Defaults = Docker Hub base, the PyTorch CPU index, no extra CA (deploy/build-image.sh overrides all three)."""
    args = _args()
    assert args["PYTHON_IMAGE"] == "python:3.11-slim-bookworm" and args["EXTRA_CA_CERTS"] == ""
    script = (REPO_ROOT / "deploy" / "build-image.sh").read_text()
    for name in ("PYTHON_IMAGE", "TORCH_SOURCE", "EXTRA_CA_CERTS", "TORCH_VERSION"):
        assert f"{name}=" in script, f"deploy/build-image.sh does not set {name}"
    # the local base is the same Debian release and Python as the production one
    base = (REPO_ROOT / "deploy" / "base-image.sh").read_text()
    assert "bookworm - " in base and "--include=python3,python3-venv" in base
    assert args["PYTHON_IMAGE"].endswith("-bookworm") and "3.11" in args["PYTHON_IMAGE"]


def test_no_pulled_frontend_and_no_buildkit_only_syntax():
    """No ``# syntax=`` line (BuildKit would pull docker/dockerfile from Docker Hub) and no ``RUN --mount``,
    so the built-in frontend and the classic builder (docker-compose 1.x) both build it."""
    text = DOCKERFILE.read_text()
    assert not re.search(r"^#\s*syntax\s*=", text, re.M | re.I)
    assert "--mount" not in " ".join(a for w, a in instructions(text) if w == "RUN")


def test_runtime_stage_installs_nothing():
    """Build tools, the wheel and pip's work stay in the build stage; the runtime stage only copies the venv and
    /app, adds the user and the writable directories."""
    final = _stages()[-1]
    runs = " ".join(a for w, a in final if w == "RUN")
    for word in ("apt-get", "pip ", "binutils", "build-essential", "/wheels"):
        assert word not in runs, f"runtime stage runs {word!r}"
    copies = [a for w, a in final if w == "COPY"]
    assert copies and all(a.startswith("--from=build ") for a in copies)
    build_runs = " ".join(a for w, a in _stages()[0] if w == "RUN")
    assert "PIP_NO_CACHE_DIR=1" in " ".join(a for w, a in _stages()[0] if w == "ENV") and "rm -rf /wheels" in build_runs


@pytest.mark.parametrize("script", ["deploy/certs/gen-certs.sh"])
def test_cert_script_lists_every_service(script: str):
    text = (REPO_ROOT / script).read_text()
    m = re.search(r"DEFAULT_SERVICES=\(([^)]*)\)", text)
    assert m and m.group(1).split() == compose.acl_users()
