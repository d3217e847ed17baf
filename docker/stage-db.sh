#!/bin/sh
# Stage a built database into a replica's own database root.
#
# Usage: stage-db.sh SRC DST
#   SRC  a complete database directory (its data.mdb), e.g. on the volume the
#        builder job writes
#   DST  the new directory, under the replica's SHAPEDB_DB_ROOT
#
# Each replica serves copies in its own root, never a directory shared with
# another replica: the root holds the pointer file (.shapedb-current) that
# every worker of ONE server follows (docs/api.md, "Admin: hot swap"), and an
# LMDB lock file (lock.mdb, beside data.mdb) must not be shared by processes
# of different PID namespaces (containers): LMDB keys its reader table and its
# per-process locks on PIDs, and two containers' servers can have the same PID.
#
# The copy is written to DST.staging-PID and renamed to DST (atomic). An
# existing DST that is the same database is left as it is (exit 0); one that
# differs is refused (exit 1): a served database is never overwritten in place
# (its readers map data.mdb), stage the new build under a new name instead.
# A copy taken while a build still writes SRC can be torn: the admin load
# verifies it and refuses it then (`shapedb load`).
set -eu
SRC=${1:?usage: stage-db.sh SRC DST}
DST=${2:?usage: stage-db.sh SRC DST}
if [ ! -f "$SRC/data.mdb" ]; then
  echo "stage-db.sh: $SRC has no data.mdb (not a built database)" >&2
  exit 2
fi
if [ -e "$DST" ]; then
  if [ -f "$DST/data.mdb" ] && cmp -s "$SRC/data.mdb" "$DST/data.mdb"; then
    echo "stage-db.sh: $DST is already a copy of $SRC"
    exit 0
  fi
  echo "stage-db.sh: $DST exists and is not a copy of $SRC; stage it under a new name" >&2
  exit 1
fi
TMP="$DST.staging-$$"
trap 'rm -rf "$TMP"' EXIT INT TERM
mkdir -p "$TMP"
cp "$SRC/data.mdb" "$TMP/data.mdb"
sync "$TMP/data.mdb"
mv "$TMP" "$DST"
trap - EXIT INT TERM
echo "stage-db.sh: staged $SRC as $DST"
