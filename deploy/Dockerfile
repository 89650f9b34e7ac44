# One image for every humanav service: CPU torch, the package (editable at /app, so
# REPO_ROOT-relative paths such as models/ and deploy/zenoh/ resolve), the models.
# Build from the repository root (compose.yaml does): docker compose build
# Each container runs `humanav run <service>`; the entrypoint is `humanav`.
#
# No `# syntax=` line and no RUN --mount: the Dockerfile builds with BuildKit's built-in
# frontend (nothing to pull) and with the classic builder alike.
#
# Build arguments (the defaults are the production build: Docker Hub and the PyTorch CPU index):
#   PYTHON_IMAGE     base image of both stages. Offline: humanav-base:bookworm, made from Debian
#                    packages by deploy/base-image.sh.
#   TORCH_SOURCE     where torch comes from: "index" (TORCH_INDEX_URL) or "wheels" (the wheel
#                    in deploy/wheels/ of the build context; deploy/build-image.sh puts it there).
#   TORCH_INDEX_URL  the CPU wheel index (TORCH_SOURCE=index).
#   EXTRA_CA_CERTS   PEM text of extra CA certificates the build stage trusts (a TLS-inspecting
#                    proxy in front of PyPI); empty = the base image's CA bundle. The runtime
#                    stage never sees it (it does not reach the network).
# Offline build in one command: deploy/build-image.sh (after deploy/base-image.sh).
ARG PYTHON_IMAGE=python:3.11-slim-bookworm

# ---------------------------------------------------------------- build stage
FROM ${PYTHON_IMAGE} AS build
ENV PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1 PYTHONDONTWRITEBYTECODE=1
ARG EXTRA_CA_CERTS=""
RUN if [ -n "$EXTRA_CA_CERTS" ]; then \
        mkdir -p /usr/local/share/ca-certificates \
        && printf '%s\n' "$EXTRA_CA_CERTS" > /usr/local/share/ca-certificates/humanav-build-extra.crt \
        && update-ca-certificates >/dev/null \
        && printf '[global]\ncert = /etc/ssl/certs/ca-certificates.crt\n' > /etc/pip.conf; \
    fi
# binutils: `strip` for torch's shared libraries (build stage only)
RUN apt-get update \
    && apt-get install -y --no-install-recommends binutils \
    && rm -rf /var/lib/apt/lists/*
RUN python -m venv /opt/venv
ENV PATH=/opt/venv/bin:$PATH
# CPU-only torch first (the largest layer, cached across code changes); the version is
# the one pinned in pyproject.toml (tests/deploy/test_dockerfile.py checks they agree).
# Every dependency has a manylinux wheel: no compiler in either stage.
ARG TORCH_VERSION=2.13.0
ARG TORCH_SOURCE=index
ARG TORCH_INDEX_URL=https://download.pytorch.org/whl/cpu
COPY deploy/wheels/ /wheels/
RUN case "$TORCH_SOURCE" in \
      index) pip install "torch==${TORCH_VERSION}" --index-url "${TORCH_INDEX_URL}" ;; \
      wheels) pip install --no-index --no-deps --find-links /wheels "torch==${TORCH_VERSION}+cpu" \
              && pip install "torch==${TORCH_VERSION}" ;; \
      *) echo "TORCH_SOURCE must be index or wheels, not '$TORCH_SOURCE'" >&2; exit 2 ;; \
    esac \
    && rm -rf /wheels
WORKDIR /app
# The dependencies next, from pyproject.toml alone (a layer of its own: a code change re-installs only
# the package). Runtime only: torch's C++ headers, CMake files, C++ test binaries and tools (protoc,
# store tests; torch_shm_manager stays) and the test suites of the installed packages are dropped;
# torch's own libraries lose their static symbol tables (strip --strip-unneeded: -90 MB).
COPY pyproject.toml README.md ./
RUN python -c "import tomllib; print('\n'.join(tomllib.load(open('pyproject.toml', 'rb'))['project']['dependencies']))" \
        > /tmp/requirements.txt \
    && pip install -r /tmp/requirements.txt \
    && site=$(python -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])') \
    && rm -rf "$site/torch/include" "$site/torch/share/cmake" "$site/torch/test" /tmp/requirements.txt \
    && find "$site/torch/bin" -type f ! -name torch_shm_manager -delete \
    && strip --strip-unneeded "$site"/torch/lib/*.so* \
    && find "$site" -depth -type d -name tests -prune -exec rm -rf {} +
COPY shared ./shared
COPY services ./services
COPY deploy/zenoh ./deploy/zenoh
COPY models ./models
RUN pip install --no-deps -e . \
    && python -m compileall -q shared services \
    && python -c "import torch, zenoh, scipy, shapely, matplotlib, fastapi, services.cli; print('torch', torch.__version__, torch.nn.Linear(4, 2)(torch.ones(1, 4)).shape)"

# ---------------------------------------------------------------- runtime stage
FROM ${PYTHON_IMAGE} AS runtime
LABEL org.opencontainers.image.title="humanav" \
      org.opencontainers.image.description="Behavioural guidance for a robotic walker: one image, one service per container"
RUN groupadd --system --gid 10001 humanav \
    && useradd --system --uid 10001 --gid humanav --groups dialout --home-dir /app --no-create-home \
       --shell /usr/sbin/nologin humanav \
    && mkdir -p /data && chown humanav:humanav /data
COPY --from=build /opt/venv /opt/venv
COPY --from=build /app /app
# writable: the data dir (named volume) and the models dir (named volume seeded from the image)
RUN chown -R humanav:humanav /app/models
ENV PATH=/opt/venv/bin:$PATH \
    PYTHONUNBUFFERED=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    HUMANAV_API__DATA_DIR=/data \
    HUMANAV_BUS__MODE=client
WORKDIR /app
USER humanav:humanav
EXPOSE 8000
# compose.yaml sets the same check per service; HUMANAV_SERVICE names the service
HEALTHCHECK --interval=10s --timeout=10s --start-period=60s --retries=3 \
    CMD humanav health "${HUMANAV_SERVICE:?set HUMANAV_SERVICE}" || exit 1
ENTRYPOINT ["humanav"]
CMD ["--help"]
