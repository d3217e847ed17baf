"""The C client against a live server returns what the Python client returns.

The C build (``clients/c/run-tests.sh``, run by ``make test`` before pytest)
provides ``clients/c/build/test_live``: for every shared vector mesh it matches
the C-computed descriptor and the raw mesh, and prints one JSON line per query.
Here the same meshes go through the Python client; entry ids must be equal,
distances equal to 1e-9, and T equal up to the frame's symmetry (the same T
when the frame index is the same).

Without the C build the test is skipped, unless SHAPEDB_REQUIRE_C=1 (as
``make test`` sets), where a missing build is a failure.
"""

import glob
import json
import os
import subprocess
from pathlib import Path

import msgpack
import numpy as np
import pytest

from shapedb import Client
from shapedb.wire import decode_array
from tests.liveserver import REPO, Server
from tests.tinydb import tiny_db_path

BINARY = REPO / "clients" / "c" / "build" / "test_live"


@pytest.fixture(scope="module")
def server():
    if not BINARY.exists():
        if os.environ.get("SHAPEDB_REQUIRE_C") == "1":
            pytest.fail(f"{BINARY} is missing: run clients/c/run-tests.sh first")
        pytest.skip("the C client is not built")
    db = Path(tiny_db_path())
    with Server(db, db_root=db.parent, token=None) as srv:
        yield srv


def test_c_and_python_clients_agree(server):
    out = subprocess.run([str(BINARY), str(REPO / "tests" / "vectors")],
                         env={**os.environ, "SHAPEDB_TEST_URL": server.url},
                         cwd=str(BINARY.parent), capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-4000:]
    rows = [json.loads(line) for line in out.stdout.splitlines() if line.startswith("{")]
    vectors = {}
    for path in glob.glob(str(REPO / "tests" / "vectors" / "*.msgpack")):
        vec = msgpack.unpackb(open(path, "rb").read())
        if "vertices" in vec:
            vectors[vec["name"]] = (decode_array(vec["vertices"]), decode_array(vec["faces"]))
    assert len(rows) >= len(vectors)
    with Client(server.url) as client:
        for row in rows:
            v, f = vectors[row["vector"]]
            res = client.match(v, f, kind=row["kind"], local=True, include_physics=False)
            assert res.entry_id == row["entry_id"], row
            assert res.distance == pytest.approx(row["distance"], abs=1e-9), row
            if res.frame == row["frame"]:
                assert np.allclose(res.T.reshape(-1), row["T"], atol=1e-9), row
