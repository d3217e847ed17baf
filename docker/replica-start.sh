#!/bin/sh
# Start one replica: stage its first database, then serve what it served last.
#
# Usage: replica-start.sh SRC NAME [shapedb serve options...]
#   SRC   the built database to start from (e.g. /builds/demo on the builder's volume)
#   NAME  its directory name under $SHAPEDB_DB_ROOT (the replica's own root)
# Environment: SHAPEDB_DB_ROOT (required), SHAPEDB_ADMIN_TOKEN, the SHAPEDB_* settings.
#
# SRC is staged as $SHAPEDB_DB_ROOT/NAME (stage-db.sh, beside this script; a
# no-op when it is already there). The replica then serves the database that
# the root's pointer file names, when there is one that still exists: a
# replica that restarts after a rolling load (`shapedb load DIR --url ...`)
# keeps serving DIR instead of going back to NAME (`shapedb serve` points the
# pointer at its --db). Otherwise it serves NAME. The last step execs
# `shapedb serve`, so the server gets the signals (SIGTERM: graceful stop).
set -eu
SRC=${1:?usage: replica-start.sh SRC NAME [serve options...]}
NAME=${2:?usage: replica-start.sh SRC NAME [serve options...]}
shift 2
ROOT=$(cd "${SHAPEDB_DB_ROOT:?replica-start.sh: set SHAPEDB_DB_ROOT to the replica's own database root}" && pwd -P)
HERE=$(dirname "$0")
sh "$HERE/stage-db.sh" "$SRC" "$ROOT/$NAME"
DB="$ROOT/$NAME"
if [ -f "$ROOT/.shapedb-current" ]; then
  LAST=$(python3 -c 'import json, sys; print(json.load(open(sys.argv[1]))["path"])' "$ROOT/.shapedb-current" 2>/dev/null || true)
  case "$LAST" in
    "$ROOT"/*) [ -f "$LAST/data.mdb" ] && DB=$LAST ;;
  esac
fi
echo "replica-start.sh: serving $DB"
exec shapedb serve --db "$DB" "$@"
