#!/usr/bin/env bash
# Install the Debian packages that some tests and benchmarks run, those not installed yet:
# the reverse proxies in front of the replicas (nginx, haproxy: tests/service/test_replicas.py,
# bench/bench_replicas.py), sox, which reads the synthesized WAVs (tests/sdk/test_sound.py,
# tests/client/test_cli_sound.py), and the headless browser of the console's tests (chromium,
# chromium-driver: tests/ui; Selenium is given /usr/bin/chromedriver, so nothing is downloaded
# at run time). Arguments name a subset; none means all of them.
# As root it installs them with apt-get (a package's own service is not needed: the tests run
# their own foreground instances). Otherwise it names the command to run and exits 0: the tests
# that need a missing package then skip, saying so, except in CI (CI=true), where they fail.
set -euo pipefail
pkgs=("$@")
[ ${#pkgs[@]} -eq 0 ] && pkgs=(nginx haproxy sox chromium chromium-driver)
need=()
for pkg in "${pkgs[@]}"; do
  dpkg -s "$pkg" >/dev/null 2>&1 || need+=("$pkg")
done
[ ${#need[@]} -eq 0 ] && exit 0
if [ "$(id -u)" -ne 0 ]; then
  echo "missing test tools: ${need[*]}; run: sudo apt-get install -y ${need[*]}" >&2
  exit 0
fi
export DEBIAN_FRONTEND=noninteractive
apt-get update -q
apt-get install -y -q "${need[@]}"
