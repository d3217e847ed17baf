#!/usr/bin/env bash
# Install the reverse proxies that tests/service/test_replicas.py and
# bench/bench_replicas.py run in front of the replicas (nginx, HAProxy), if
# missing. As root it installs the Debian packages with apt-get (the packages'
# own service is not needed: the tests run their own foreground instances).
# Otherwise it names the command to run and exits 0: the test then skips,
# saying so, except in CI (CI=true), where it fails.
set -euo pipefail
need=()
for pkg in nginx haproxy; do
  command -v "$pkg" >/dev/null 2>&1 || [ -x "/usr/sbin/$pkg" ] || need+=("$pkg")
done
[ ${#need[@]} -eq 0 ] && exit 0
if [ "$(id -u)" -ne 0 ]; then
  echo "missing reverse proxies: ${need[*]}; run: sudo apt-get install -y ${need[*]}" >&2
  exit 0
fi
export DEBIAN_FRONTEND=noninteractive
apt-get update -q
apt-get install -y -q "${need[@]}"
