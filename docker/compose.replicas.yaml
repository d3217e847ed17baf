# Two replicas of the service behind HAProxy, the one-shot builder job, and the
# volume of built databases it writes (docs/deployment.md).
#   SHAPEDB_ADMIN_TOKEN=... docker compose -f docker/compose.replicas.yaml up -d
#   curl -s http://127.0.0.1:8000/readyz                           # through the proxy
# A rolling load of a new build (each replica's own address, one at a time):
#   docker compose -f docker/compose.replicas.yaml run --rm build-db \
#       shapedb build --preset demo --out /data/demo-2 --no-progress
#   for r in replica-1 replica-2; do
#     docker compose -f docker/compose.replicas.yaml exec $r sh /opt/replica/stage-db.sh /builds/demo-2 /data/demo-2
#   done
#   shapedb load demo-2 --url http://127.0.0.1:8001 --url http://127.0.0.1:8002
# (or, without shapedb on the host, from inside a replica's container:
#   docker compose -f docker/compose.replicas.yaml exec replica-1 \
#       shapedb load demo-2 --url http://replica-1:8000 --url http://replica-2:8000)
#
# Layout: the builder writes complete databases on `builds`; each replica has
# its own volume for its database root (/data: its pointer file and its copies
# of the databases, staged from `builds` by docker/stage-db.sh) and mounts
# `builds` read-only. Replicas never serve one directory together: the pointer
# file is per server, and LMDB's lock file must not be shared across PID
# namespaces (docker/stage-db.sh says why). More replicas: copy a replica-N
# block (its own volume and admin port) and add its server to
# docker/haproxy.compose.cfg (python3 docker/render-proxy.py haproxy ...).
name: shapedb-replicas

x-replica: &replica
  build:
    context: ..
    dockerfile: docker/Dockerfile
    target: service
  image: shapedb-service
  # Stage /builds/demo as /data/demo on the first start, then serve the
  # database this replica served last (a restart keeps a rolled-out one).
  command: ["sh", "/opt/replica/replica-start.sh", "/builds/demo", "demo",
            "--host", "0.0.0.0", "--port", "8000", "--workers", "2"]
  depends_on:
    build-db:
      condition: service_completed_successfully
  environment:
    SHAPEDB_DB_ROOT: /data
    SHAPEDB_ADMIN_TOKEN: ${SHAPEDB_ADMIN_TOKEN:-}
  healthcheck:
    test: ["CMD", "python", "-c", "import sys, urllib.request; sys.exit(0 if urllib.request.urlopen('http://127.0.0.1:8000/readyz', timeout=2).status == 200 else 1)"]
    interval: 5s
    timeout: 3s
    start_period: 120s
    retries: 3
  restart: unless-stopped

services:
  build-db:
    build:
      context: ..
      dockerfile: docker/Dockerfile
      target: builder
    command: ["shapedb", "build", "--preset", "demo", "--out", "/data/demo", "--no-progress"]
    volumes:
      - builds:/data
    restart: "no"

  replica-1:
    <<: *replica
    ports:
      - "127.0.0.1:8001:8000"   # admin address of this replica (shapedb load --url)
    volumes:
      - builds:/builds:ro
      - replica-1:/data
      - ./stage-db.sh:/opt/replica/stage-db.sh:ro
      - ./replica-start.sh:/opt/replica/replica-start.sh:ro

  replica-2:
    <<: *replica
    ports:
      - "127.0.0.1:8002:8000"
    volumes:
      - builds:/builds:ro
      - replica-2:/data
      - ./stage-db.sh:/opt/replica/stage-db.sh:ro
      - ./replica-start.sh:/opt/replica/replica-start.sh:ro

  proxy:
    image: haproxy:2.6
    command: ["haproxy", "-db", "-f", "/usr/local/etc/haproxy/haproxy.cfg"]
    depends_on:
      replica-1:
        condition: service_healthy
      replica-2:
        condition: service_healthy
    ports:
      - "127.0.0.1:8000:8080"
    volumes:
      - ./haproxy.compose.cfg:/usr/local/etc/haproxy/haproxy.cfg:ro
    restart: unless-stopped

volumes:
  builds: {}
  replica-1: {}
  replica-2: {}
