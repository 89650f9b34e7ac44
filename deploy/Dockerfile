# syntax=docker/dockerfile:1
# One image for every humanav service: CPU torch, the package (editable at /app, so
# REPO_ROOT-relative paths such as models/ and deploy/zenoh/ resolve), the models.
# Build from the repository root (compose.yaml does): docker compose build
# Each container runs `humanav run <service>`; the entrypoint is `humanav`.
ARG PYTHON_IMAGE=python:3.11-slim-bookworm

# ---------------------------------------------------------------- build stage
FROM ${PYTHON_IMAGE} AS build
ENV PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1 PYTHONDONTWRITEBYTECODE=1
RUN apt-get update \
    && apt-get install -y --no-install-recommends build-essential \
    && rm -rf /var/lib/apt/lists/*
RUN python -m venv /opt/venv
ENV PATH=/opt/venv/bin:$PATH
# CPU-only torch first (the largest layer, cached across code changes); the version is
# the one pinned in pyproject.toml (tests/deploy/test_dockerfile.py checks they agree).
ARG TORCH_VERSION=2.13.0
RUN pip install "torch==${TORCH_VERSION}" --index-url https://download.pytorch.org/whl/cpu
WORKDIR /app
COPY pyproject.toml README.md ./
COPY shared ./shared
COPY services ./services
COPY deploy/zenoh ./deploy/zenoh
RUN pip install -e . && python -m compileall -q shared services
# models/ is optional at build time (trained models, behavioural maps): copied when present.
RUN --mount=type=bind,source=.,target=/ctx \
    mkdir -p /app/models && if [ -d /ctx/models ]; then cp -a /ctx/models/. /app/models/; fi

# ---------------------------------------------------------------- runtime stage
FROM ${PYTHON_IMAGE} AS runtime
LABEL org.opencontainers.image.title="humanav" \
      org.opencontainers.image.description="Behavioural guidance for a robotic walker: one image, one service per container"
RUN groupadd --system --gid 10001 humanav \
    && useradd --system --uid 10001 --gid humanav --groups dialout --home-dir /app --no-create-home \
       --shell /usr/sbin/nologin humanav
COPY --from=build /opt/venv /opt/venv
COPY --from=build /app /app
# writable: the data dir (named volume) and the models dir (named volume seeded from the image)
RUN mkdir -p /data && chown -R humanav:humanav /data /app/models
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
