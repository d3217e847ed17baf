#!/bin/sh
# The install steps of the service image, in one place: docker/Dockerfile runs
# them, and tests/service/test_api_docker.py runs them in a temporary venv (no
# Docker engine there). The service image gets the SDK (with mesh-file
# support) and the server package WITHOUT the builder's heavy extras
# (pytetwild, scikit-fem, coacd, dask), then checks that importing the service
# pulls in none of them.
#
# Usage: image-steps.sh REPO VENV
#   REPO  the repository checkout (only pyproject.toml, setup.py, service/,
#         store/ and clients/python/ are staged and installed; builder/ is
#         left out)
#   VENV  the virtual environment to create (or reuse) and install into
# Environment:
#   PYTHON      interpreter creating the venv (default python3)
#   VENV_ARGS   extra `python -m venv` arguments
#   PIP         pip command (default "$VENV/bin/python -m pip")
#   PIP_ARGS    extra pip install arguments
#   INSTALL     "pip" (default, the image) or "path": put the staged sources
#               on the venv's path with a .pth file instead of pip-installing
#               them (the offline test: no build backend, no index needed;
#               third-party packages must then be visible to the venv); the
#               compiled extensions (service/index/_scan.c,
#               service/fastpath/_fastmatch.c) are then built in place
#               with setup.py build_ext
# Both ways need a C compiler and the Python headers (the Dockerfile's
# service-build stage installs gcc; the service image itself has none).
set -eu
REPO=${1:?usage: image-steps.sh REPO VENV}
VENV=${2:?usage: image-steps.sh REPO VENV}
PYTHON=${PYTHON:-python3}
INSTALL=${INSTALL:-pip}
[ -x "$VENV/bin/python" ] || "$PYTHON" -m venv ${VENV_ARGS:-} "$VENV"
if [ "$INSTALL" = path ]; then
  STAGE="$VENV/src"
  rm -rf "$STAGE" && mkdir -p "$STAGE"
else
  STAGE=$(mktemp -d)
  trap 'rm -rf "$STAGE"' EXIT
fi

# 1. stage the service-only sources
mkdir -p "$STAGE/clients"
cp "$REPO/pyproject.toml" "$REPO/setup.py" "$STAGE/"
cp -R "$REPO/service" "$STAGE/service"
cp -R "$REPO/store" "$STAGE/store"
cp -R "$REPO/clients/python" "$STAGE/clients/python"
find "$STAGE" \( -name '__pycache__' -o -name '*.egg-info' -o -name 'build' -o -name '*.so' \) -prune -exec rm -rf {} +

# 2. the two packages (no [builder] extra)
if [ "$INSTALL" = path ]; then
  SITE=$("$VENV/bin/python" -c "import sysconfig; print(sysconfig.get_paths()['purelib'])")
  printf '%s\n%s\n' "$STAGE" "$STAGE/clients/python" > "$SITE/_shapedb_staged.pth"
  (cd "$STAGE" && "$VENV/bin/python" setup.py -q build_ext --inplace --build-temp "$STAGE/build")
else
  PIP=${PIP:-"$VENV/bin/python -m pip"}
  $PIP install --no-cache-dir ${PIP_ARGS:-} "$STAGE/clients/python[files]"
  $PIP install --no-cache-dir ${PIP_ARGS:-} "$STAGE"
fi

# 3. the check: the service app imports no builder module
cd /
"$VENV/bin/python" - <<'PY'
import importlib.util
import sys

import service.app  # noqa: F401

heavy = ("builder", "skfem", "pytetwild", "coacd", "distributed", "dask")
bad = sorted(m for m in sys.modules if m.split(".")[0] in heavy)
assert not bad, f"the service imports builder modules: {bad}"
assert importlib.util.find_spec("builder") is None, "the builder package is installed in the service image"
print("service-only install OK:", service.app.__file__)
PY
