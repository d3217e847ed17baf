#!/usr/bin/env bash
# The service's compiled extensions (service/index/_scan.c, the index scans,
# and service/fastpath/_fastmatch.c, which parses request bodies from the
# network and calls those scans): run their tests again against a build with
# AddressSanitizer + UndefinedBehaviorSanitizer. Both are built in a temporary
# copy of service/ that is put first on the import path; the checkout's own
# build is not touched. Exits non-zero on any failure or sanitizer report.
#
# Usage: tests/service/run-asan.sh [PYTHON]   (default .venv/bin/python)
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
py="${1:-$repo/.venv/bin/python}"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
cp -r "$repo/service" "$repo/setup.py" "$repo/pyproject.toml" "$work/"
find "$work/service" -name '*.so' -delete
san="-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=all"
(cd "$work" && CFLAGS="-O1 -g $san" LDFLAGS="$san" "$py" setup.py -q build_ext --inplace >/dev/null 2>&1) \
  || { echo "run-asan: building the sanitized extensions failed" >&2; exit 1; }
preload="$(gcc -print-file-name=libasan.so) $(gcc -print-file-name=libubsan.so)"
export PYTHONPATH="$work" LD_PRELOAD="$preload"
export ASAN_OPTIONS=detect_leaks=0:abort_on_error=1 UBSAN_OPTIONS=halt_on_error=1:print_stacktrace=1
# -P and --import-mode=append: neither the working directory nor the test
# folders may come before the sanitized copy on the import path.
cd "$repo"
"$py" -P -c "import sys, service.index._scan as s, service.fastpath._fastmatch as f
bad = [m.__file__ for m in (s, f) if not m.__file__.startswith('$work')]
sys.exit('run-asan: ' + ', '.join(bad) + ' not the sanitized build' if bad else 0)"
echo "== service/index, service/fastpath: tests against the address + undefined sanitizers build"
"$py" -P -m pytest -q -p no:cacheprovider --import-mode=append tests/service/test_fastmatch.py \
  tests/service/test_index.py
