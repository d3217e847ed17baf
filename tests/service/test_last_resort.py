"""A bug in a route answers the typed 500 and keeps the keep-alive connection (real uvicorn)."""

from __future__ import annotations

import socket
import threading
import time

import httpx
import uvicorn

from service.app import create_app
from service.settings import Settings


def test_unhandled_exception_is_a_typed_500_on_a_live_connection():
    app = create_app(Settings())

    @app.get("/v1/_bug")
    async def bug():
        raise RuntimeError("a bug in a route")

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="critical"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    try:
        deadline = time.monotonic() + 30
        while not server.started and time.monotonic() < deadline:
            time.sleep(0.05)
        assert server.started
        peers = set()
        with httpx.Client(base_url=f"http://127.0.0.1:{port}") as c:
            for _ in range(3):  # one connection: each answer leaves it open for the next request
                r = c.get("/v1/_bug", extensions={"trace": lambda name, info: peers.add(
                    id(info.get("return_value"))) if name == "connection.connect_tcp.complete" else None})
                assert r.status_code == 500
                assert r.json() == {"error": {"code": "internal_error", "message": "internal error (logged)"}}
            assert c.get("/healthz").status_code == 200
        assert len(peers) == 1, "the server closed the connection after a 500"
        text = httpx.get(f"http://127.0.0.1:{port}/metrics").text
        assert 'route="/v1/_bug",status="500"} 3.0' in text
    finally:
        server.should_exit = True
        thread.join(30)
