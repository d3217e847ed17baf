#!/usr/bin/env bash
# Install the browser that tests/ui drives (headless Chromium and its chromedriver, Debian's
# packages), if missing. As root it installs them with apt-get; otherwise it names the command
# to run and exits 0: the browser tests then skip, saying so, except in CI (CI=true), where they
# fail. Selenium is given /usr/bin/chromedriver, so it downloads no browser or driver.
set -euo pipefail
need=()
[ -x /usr/bin/chromium ] || need+=(chromium)
[ -x /usr/bin/chromedriver ] || need+=(chromium-driver)
[ ${#need[@]} -eq 0 ] && exit 0
if [ "$(id -u)" -ne 0 ]; then
  echo "missing browser packages: ${need[*]}; run: sudo apt-get install -y ${need[*]}" >&2
  exit 0
fi
export DEBIAN_FRONTEND=noninteractive
apt-get update -q
apt-get install -y -q "${need[@]}"
