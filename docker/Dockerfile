# syntax=docker/dockerfile:1
# shapedb images. Targets:
#   service (default, last): the lookup service only - SDK + server package,
#            no builder extras; non-root; the database is a volume at /data.
#   builder: the offline pipeline (pytetwild, scikit-fem, coacd), the
#            one-shot job of docker/compose.yaml that writes the database.
# Build from the repository root: docker build -f docker/Dockerfile -t shapedb .

FROM python:3.11-slim AS base
ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 PATH=/opt/shapedb/bin:$PATH
RUN useradd --system --uid 10001 --no-create-home --shell /usr/sbin/nologin shapedb \
 && mkdir -p /data && chown shapedb:shapedb /data

# ---------------------------------------------------------------- builder job
FROM base AS builder
RUN apt-get update && apt-get install -y --no-install-recommends gcc libc6-dev \
 && rm -rf /var/lib/apt/lists/*
COPY . /repo
RUN python -m venv /opt/shapedb \
 && /opt/shapedb/bin/pip install --no-cache-dir "/repo/clients/python[files]" "/repo[builder]" \
 && rm -rf /repo
USER shapedb
VOLUME /data
CMD ["shapedb", "build", "--preset", "demo", "--out", "/data/demo"]

# ----------------------------------------------------- service install stage
# gcc compiles the index scan (service/index/_scan.c) and the match fast path
# (service/fastpath/_fastmatch.c); the service image
# below gets only the installed venv, no compiler.
FROM base AS service-build
RUN apt-get update && apt-get install -y --no-install-recommends gcc libc6-dev \
 && rm -rf /var/lib/apt/lists/*
COPY . /repo
RUN sh /repo/docker/image-steps.sh /repo /opt/shapedb

# ------------------------------------------------------------------- service
FROM base AS service
COPY --from=service-build /opt/shapedb /opt/shapedb
# LMDB read-only with a lock file: the volume must be writable by this user
# (lock.mdb and the pointer file /data/.shapedb-current live there).
ENV SHAPEDB_DB_ROOT=/data
USER shapedb
VOLUME /data
EXPOSE 8000
HEALTHCHECK --interval=10s --timeout=3s --start-period=120s --retries=3 \
  CMD ["python", "-c", "import sys, urllib.request; sys.exit(0 if urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=2).status == 200 else 1)"]
CMD ["shapedb", "serve", "--db", "/data/demo", "--host", "0.0.0.0", "--port", "8000"]
