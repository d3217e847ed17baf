#!/usr/bin/env bash
# Configure, build and test the C client twice: a plain release build in
# clients/c/build, then with AddressSanitizer + UndefinedBehaviorSanitizer in
# clients/c/build-asan. Exits non-zero on any failure (warnings are errors).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
jobs="$(nproc 2>/dev/null || echo 2)"
common=(-DCMAKE_C_FLAGS="-Werror")

echo "== clients/c: release build (build/)"
cmake -S "$here" -B "$here/build" -DCMAKE_BUILD_TYPE=Release "${common[@]}" >/dev/null
cmake --build "$here/build" -j "$jobs"
(cd "$here/build" && ctest --output-on-failure)

echo "== clients/c: address + undefined sanitizers (build-asan/)"
san="-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=all"
cmake -S "$here" -B "$here/build-asan" -DCMAKE_BUILD_TYPE=Debug \
  -DCMAKE_C_FLAGS="-Werror -O1 -g $san" \
  -DCMAKE_EXE_LINKER_FLAGS="$san" -DCMAKE_SHARED_LINKER_FLAGS="$san" \
  -DSHAPEDB_BUILD_BENCH=OFF >/dev/null
cmake --build "$here/build-asan" -j "$jobs"
(cd "$here/build-asan" && \
  UBSAN_OPTIONS=halt_on_error=1:print_stacktrace=1 \
  ASAN_OPTIONS=detect_leaks=1:abort_on_error=0:allocator_may_return_null=0 \
  ctest --output-on-failure)
echo "== clients/c: all tests passed"
