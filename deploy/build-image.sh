#!/usr/bin/env bash
# Build the humanav image where only PyPI and the Debian mirror are reachable (no Docker Hub,
# no PyTorch index), from the repository root:
#
#   deploy/base-image.sh            # once: humanav-base:bookworm from Debian packages
#   deploy/build-image.sh           # humanav:latest on it
#
# What differs from `docker compose build` (production), all through deploy/Dockerfile's build
# arguments: PYTHON_IMAGE=humanav-base:bookworm instead of python:3.11-slim-bookworm;
# TORCH_SOURCE=wheels: the CPU wheel of the pinned torch, fetched into deploy/wheels/ by this
# machine's pip (its find-links / index settings, `pip config list`) instead of the PyTorch CPU
# index; EXTRA_CA_CERTS: this machine's locally added CA certificates
# (/usr/local/share/ca-certificates/*.crt), trusted by the build stage only.
#
# Options:
#   -t, --tag TAG          image tag (default: $HUMANAV_IMAGE, else humanav:latest)
#   --base IMAGE           base image (default humanav-base:bookworm)
#   --torch-wheel FILE     use this torch wheel (copied into deploy/wheels/)
#   --torch-index URL      install torch from this index instead of a wheel (TORCH_SOURCE=index)
#   --ca FILE              extra CA certificate(s) (repeatable; default: the locally added ones)
#   --no-ca                no extra CA certificate
#   -- ARGS...             passed to docker build (e.g. --no-cache)
# Environment: DOCKER (docker client, default docker), PYTHON (whose pip fetches the wheel,
# default .venv/bin/python, else python3).
set -euo pipefail
cd "$(dirname "$0")/.."

tag=${HUMANAV_IMAGE:-humanav:latest}
base=humanav-base:bookworm
torch_wheel=""
torch_index=""
cas=()
no_ca=0
extra=()
while [ $# -gt 0 ]; do
    case "$1" in
        -t|--tag) tag=$2; shift 2 ;;
        --base) base=$2; shift 2 ;;
        --torch-wheel) torch_wheel=$2; shift 2 ;;
        --torch-index) torch_index=$2; shift 2 ;;
        --ca) cas+=("$2"); shift 2 ;;
        --no-ca) no_ca=1; shift ;;
        --) shift; extra=("$@"); break ;;
        -h|--help) sed -n '2,/^set -euo/p' "$0" | sed '$d; s/^# \{0,1\}//'; exit 0 ;;
        *) echo "build-image.sh: unknown option $1 (see --help)" >&2; exit 2 ;;
    esac
done
die() { echo "build-image.sh: $*" >&2; exit 2; }

# ---- a docker client that can build: buildx, or a pre-23 client (BuildKit in the daemon, DOCKER_BUILDKIT=1),
# ---- else the classic builder (the Dockerfile uses nothing BuildKit-only)
builder=()
for d in "${DOCKER:-docker}" /usr/bin/docker; do
    command -v "$d" >/dev/null 2>&1 || continue
    if "$d" buildx version >/dev/null 2>&1; then builder=("$d" buildx build --load); break; fi
    v=$("$d" version --format '{{.Client.Version}}' 2>/dev/null || true)
    if [[ "$v" =~ ^([0-9]+)\. ]] && [ "${BASH_REMATCH[1]}" -lt 23 ]; then builder=(env DOCKER_BUILDKIT=1 "$d" build); break; fi
done
if [ ${#builder[@]} -eq 0 ]; then
    command -v "${DOCKER:-docker}" >/dev/null 2>&1 || die "no docker client (apt-get install docker.io)"
    builder=(env DOCKER_BUILDKIT=0 "${DOCKER:-docker}" build)
fi
docker_cli=${builder[0]}; [ "$docker_cli" = env ] && docker_cli=${builder[2]}
"$docker_cli" info >/dev/null 2>&1 || die "no Docker engine answers ($docker_cli info failed; start dockerd)"
"$docker_cli" image inspect "$base" >/dev/null 2>&1 || die "base image $base not found: run deploy/base-image.sh first"
if [ "${builder[1]}" != "DOCKER_BUILDKIT=0" ] && [ ! -t 1 ]; then extra=(--progress=plain "${extra[@]}"); fi

# ---- torch
version=$(sed -n 's/^ *"torch==\([^"]*\)".*/\1/p' pyproject.toml)
[ -n "$version" ] || die "no torch==VERSION pin in pyproject.toml"
args=(--build-arg "PYTHON_IMAGE=$base" --build-arg "TORCH_VERSION=$version")
if [ -n "$torch_index" ]; then
    args+=(--build-arg TORCH_SOURCE=index --build-arg "TORCH_INDEX_URL=$torch_index")
else
    pattern="torch-${version}+cpu-cp311-cp311-*.whl"
    if [ -n "$torch_wheel" ]; then
        [ -f "$torch_wheel" ] || die "no file $torch_wheel"
        case "$(basename "$torch_wheel")" in $pattern) ;; *) die "$torch_wheel is not a $pattern (the CPU build of the pinned torch)" ;; esac
        cp -f "$torch_wheel" deploy/wheels/
    elif ! compgen -G "deploy/wheels/$pattern" >/dev/null; then
        py=${PYTHON:-}
        [ -n "$py" ] || { [ -x .venv/bin/python ] && py=.venv/bin/python; } || py=python3
        echo "build-image.sh: fetching torch==$version+cpu with $py -m pip (this machine's pip settings)"
        "$py" -m pip download --quiet --no-deps --only-binary=:all: --dest deploy/wheels "torch==${version}+cpu" \
            || die "pip found no torch $version+cpu wheel: pass --torch-wheel FILE or --torch-index URL"
    fi
    compgen -G "deploy/wheels/$pattern" >/dev/null || die "no deploy/wheels/$pattern"
    args+=(--build-arg TORCH_SOURCE=wheels)
fi

# ---- extra CA certificates (PEM text as a build argument; the build stage only)
if [ "$no_ca" = 0 ]; then
    if [ ${#cas[@]} -eq 0 ]; then
        shopt -s nullglob
        cas=(/usr/local/share/ca-certificates/*.crt /usr/local/share/ca-certificates/*/*.crt)
        shopt -u nullglob
    fi
    if [ ${#cas[@]} -gt 0 ]; then
        pem=$(cat "${cas[@]}")
        [ ${#pem} -lt 100000 ] || die "extra CA certificates are ${#pem} bytes; pass only the ones to add (--ca FILE)"
        args+=(--build-arg "EXTRA_CA_CERTS=$pem")
        echo "build-image.sh: build stage trusts ${#cas[@]} extra CA file(s): ${cas[*]}"
    fi
fi

start=$(date +%s)
echo "build-image.sh: ${builder[*]} -t $tag (base $base, torch $version from ${torch_index:-deploy/wheels/})"
"${builder[@]}" -f deploy/Dockerfile -t "$tag" "${args[@]}" "${extra[@]}" .
size=$("$docker_cli" image inspect -f '{{.Size}}' "$tag")
echo "build-image.sh: $tag built in $(( $(date +%s) - start )) s, $(( size / 1000000 )) MB"
