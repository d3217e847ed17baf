# The service and a one-shot builder job that writes the database volume.
#   docker compose -f docker/compose.yaml up
# The builder runs first (a rerun resumes or skips a finished build), then the
# service serves /data/demo. Set SHAPEDB_ADMIN_TOKEN (>= 16 characters) to
# enable the admin routes; hot loads must stay under /data.
name: shapedb

services:
  build-db:
    build:
      context: ..
      dockerfile: docker/Dockerfile
      target: builder
    command: ["shapedb", "build", "--preset", "demo", "--out", "/data/demo", "--no-progress"]
    volumes:
      - shapedb-data:/data
    restart: "no"

  service:
    build:
      context: ..
      dockerfile: docker/Dockerfile
      target: service
    command: ["shapedb", "serve", "--db", "/data/demo", "--host", "0.0.0.0", "--port", "8000", "--workers", "2"]
    depends_on:
      build-db:
        condition: service_completed_successfully
    environment:
      SHAPEDB_DB_ROOT: /data
      SHAPEDB_ADMIN_TOKEN: ${SHAPEDB_ADMIN_TOKEN:-}
    ports:
      - "127.0.0.1:8000:8000"
    volumes:
      - shapedb-data:/data
    restart: unless-stopped

volumes:
  shapedb-data: {}
