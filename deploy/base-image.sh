#!/usr/bin/env bash
# A Python 3.11 base image from Debian packages alone, for machines that cannot pull
# python:3.11-slim-bookworm from Docker Hub (only the Debian mirror is needed):
#
#   deploy/base-image.sh [TAG]            # default humanav-base:bookworm
#
# then build the humanav image on it: deploy/build-image.sh (--build-arg PYTHON_IMAGE=TAG).
# Debian bookworm minbase + python3 (3.11), python3-venv, ca-certificates; no docs, man pages
# or translations. Needs mmdebstrap (apt-get install mmdebstrap) and a running Docker engine;
# as root mmdebstrap builds in a chroot, otherwise it needs user namespaces (uidmap).
# Environment: DEBIAN_MIRROR (default http://deb.debian.org/debian), DEBIAN_SECURITY
# (default http://deb.debian.org/debian-security), DOCKER (default docker).
set -euo pipefail

tag=${1:-humanav-base:bookworm}
mirror=${DEBIAN_MIRROR:-http://deb.debian.org/debian}
security=${DEBIAN_SECURITY:-http://deb.debian.org/debian-security}
docker=${DOCKER:-docker}

command -v mmdebstrap >/dev/null || { echo "base-image.sh: mmdebstrap not found (apt-get install mmdebstrap)" >&2; exit 2; }
"$docker" info >/dev/null 2>&1 || { echo "base-image.sh: no Docker engine answers ($docker info failed)" >&2; exit 2; }

start=$(date +%s)
mmdebstrap --variant=minbase --quiet \
    --include=python3,python3-venv,python-is-python3,ca-certificates \
    --aptopt='Acquire::Languages "none"' \
    --dpkgopt='path-exclude=/usr/share/doc/*' --dpkgopt='path-include=/usr/share/doc/*/copyright' \
    --dpkgopt='path-exclude=/usr/share/man/*' --dpkgopt='path-exclude=/usr/share/info/*' \
    --dpkgopt='path-exclude=/usr/share/locale/*' --dpkgopt='path-include=/usr/share/locale/locale.alias' \
    bookworm - \
    "deb $mirror bookworm main" "deb $mirror bookworm-updates main" "deb $security bookworm-security main" \
  | "$docker" import \
        --change 'ENV LANG=C.UTF-8' \
        --change 'ENV PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' \
        --change 'CMD ["python3"]' \
        --message "humanav base: Debian bookworm minbase + python3 (deploy/base-image.sh)" \
        - "$tag" >/dev/null
echo "base-image.sh: $tag ($("$docker" image inspect -f '{{.Size}}' "$tag" | awk '{printf "%.0f MB", $1/1e6}'), $(( $(date +%s) - start )) s)"
