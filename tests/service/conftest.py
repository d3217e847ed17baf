"""The service tests' shared fixtures: one real uvicorn server per test module, and its HTTP client.

``server`` serves a fresh copy of the tiny database (tests/service/support.py,
``make_root``) under the module's own root, with the environment of
``server_env`` (empty unless the module overrides it, e.g. with small limits).
A module that needs another database defines its own ``server``; ``http``
then talks to that one.
"""

from __future__ import annotations

import pytest
from support import Server, make_root


@pytest.fixture(scope="module")
def server_env() -> dict:
    """Extra environment variables of the module's server (``SHAPEDB_*`` settings)."""
    return {}


@pytest.fixture(scope="module")
def server(tmp_path_factory, request, server_env):
    root, db = make_root(tmp_path_factory.mktemp(request.module.__name__.rpartition(".")[2]))
    with Server(db, root, env=server_env) as s:
        yield s


@pytest.fixture(scope="module")
def http(server):
    with server.client() as c:
        yield c
