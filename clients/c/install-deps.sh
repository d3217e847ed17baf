#!/usr/bin/env bash
# Install the Debian packages the C client's build and tests need, if missing.
# As root it installs them with apt-get; otherwise it names the command to run.
set -euo pipefail
need=()
for pkg in build-essential cmake pkg-config libcurl4-openssl-dev libmsgpack-dev; do
  dpkg -s "$pkg" >/dev/null 2>&1 || need+=("$pkg")
done
[ ${#need[@]} -eq 0 ] && exit 0
if [ "$(id -u)" -ne 0 ]; then
  echo "missing system packages: ${need[*]}; run: sudo apt-get install -y ${need[*]}" >&2
  exit 1
fi
export DEBIAN_FRONTEND=noninteractive
apt-get update -q
apt-get install -y -q "${need[@]}"
