#!/usr/bin/env bash
# Vendor the console's JavaScript libraries into service/ui/vendor/ from the npm registry, at the
# pinned versions, each tarball checked against its pinned integrity (npm's sha512), with its
# licence: three.js (the core module and the addons the console imports) and @msgpack/msgpack
# (its ES modules). Run it again after changing a pin; it needs npm, and only at vendoring
# time: the service serves the files it leaves, and nothing is fetched when the console runs.
set -euo pipefail
THREE_VERSION=0.187.0
THREE_INTEGRITY=sha512-Qiu7R+Cmh8CstZsY1uJOSWnVlfo7ZtNLV7mF8Jltk3LB3AtDu9cRZlcnRKkAk8Y4z6KKw35z7Y7Urd7jWY8etA==
MSGPACK_VERSION=3.1.3
MSGPACK_INTEGRITY=sha512-47XIizs9XZXvuJgoaJUIE2lFoID8ugvc0jzSHP+Ptfk8nTbnR8g788wv48N03Kx0UkAv559HWRQ3yzOgzlRNUA==
# The three.js addons the console imports (examples/jsm/...), and what they import in turn.
THREE_ADDONS=(controls/OrbitControls.js loaders/GLTFLoader.js loaders/OBJLoader.js loaders/PLYLoader.js
              loaders/STLLoader.js utils/BufferGeometryUtils.js utils/SkeletonUtils.js)

here="$(cd "$(dirname "$0")" && pwd)"
out="$here/vendor"
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT

# unpack NAME VERSION INTEGRITY DIR: the package's tarball, checked, unpacked into DIR.
unpack() {
  local json
  json="$(cd "$tmp" && npm pack --json --silent "$1@$2")"
  local got file
  got="$(printf '%s' "$json" | python3 -c 'import json, sys; print(json.load(sys.stdin)[0]["integrity"])')"
  file="$(printf '%s' "$json" | python3 -c 'import json, sys; print(json.load(sys.stdin)[0]["filename"])')"
  if [ "$got" != "$3" ]; then
    echo "$1@$2: integrity $got is not the pinned $3" >&2
    exit 1
  fi
  mkdir -p "$4"
  tar -xzf "$tmp/$file" -C "$4" --strip-components=1
}

unpack three "$THREE_VERSION" "$THREE_INTEGRITY" "$tmp/three"
unpack @msgpack/msgpack "$MSGPACK_VERSION" "$MSGPACK_INTEGRITY" "$tmp/msgpack"

rm -rf "$out"
mkdir -p "$out/three/build" "$out/msgpack"
cp "$tmp/three/LICENSE" "$out/three/LICENSE"
# three.module.js imports three.core.js (r171 on): copy both when present.
for f in three.module.js three.core.js; do
  [ -f "$tmp/three/build/$f" ] && cp "$tmp/three/build/$f" "$out/three/build/$f"
done
for addon in "${THREE_ADDONS[@]}"; do
  mkdir -p "$out/three/examples/jsm/$(dirname "$addon")"
  cp "$tmp/three/examples/jsm/$addon" "$out/three/examples/jsm/$addon"
done
cp "$tmp/msgpack/LICENSE" "$out/msgpack/LICENSE"
# The ES modules without their source-map comments (the maps are not vendored).
(cd "$tmp/msgpack" && find dist.esm -name '*.mjs') | while read -r f; do
  mkdir -p "$out/msgpack/$(dirname "$f")"
  grep -v '^//# sourceMappingURL=' "$tmp/msgpack/$f" > "$out/msgpack/$f"
done
cat > "$out/VERSIONS" <<VERSIONS
three $THREE_VERSION $THREE_INTEGRITY
@msgpack/msgpack $MSGPACK_VERSION $MSGPACK_INTEGRITY
VERSIONS
echo "vendored three $THREE_VERSION and @msgpack/msgpack $MSGPACK_VERSION into $out"
