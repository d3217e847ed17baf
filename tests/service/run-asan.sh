#!/usr/bin/env bash
# The service's compiled extension (service/index/_scan.c and _fastmatch.c)
# parses request bodies from the network: run its tests again against a build
# with AddressSanitizer + UndefinedBehaviorSanitizer. The extension is built
# in a temporary copy of service/ that is put first on the import path; the
# checkout's own build is not touched. Exits non-zero on any failure or
# sanitizer report.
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
  || { echo "run-asan: building the sanitized extension failed" >&2; exit 1; }
preload="$(gcc -print-file-name=libasan.so) $(gcc -print-file-name=libubsan.so)"
export PYTHONPATH="$work" LD_PRELOAD="$preload"
export ASAN_OPTIONS=detect_leaks=0:abort_on_error=1 UBSAN_OPTIONS=halt_on_error=1:print_stacktrace=1
# -P and --import-mode=append: neither the working directory nor the test
# folders may come before the sanitized copy on the import path.
cd "$repo"
"$py" -P -c "import sys, service.index._scan as m; sys.exit(0 if m.__file__.startswith('$work') else 'run-asan: '
             + m.__file__ + ' is not the sanitized build')"
echo "== service/index: tests against the address + undefined sanitizers build"
"$py" -P -m pytest -q -p no:cacheprovider --import-mode=append tests/service/test_fastmatch.py \
  tests/service/test_index.py
