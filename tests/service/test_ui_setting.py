"""The web console's static files at /ui (service/routers/ui.py) and ``SHAPEDB_UI``: on by
default, served from the service package, every module the page imports resolved under /ui (no
address elsewhere); off, /ui is the typed 404 of an unknown route."""

from __future__ import annotations

import asyncio
import json
import re

import httpx

from service.app import create_app
from service.routers.ui import UI_DIR
from service.settings import Settings
from service.state import DatabaseState


class App:
    """GETs of an app with no database (its lifespan not run): static files need none."""

    def __init__(self, **settings):
        self.app = create_app(Settings(db=None, **settings))
        self.app.state.db = DatabaseState()

    def get(self, path: str, follow_redirects: bool = True) -> httpx.Response:
        async def one():
            async with httpx.AsyncClient(transport=httpx.ASGITransport(app=self.app), base_url="http://test",
                                         follow_redirects=follow_redirects) as c:
                return await c.get(path)

        return asyncio.run(one())


def importmap(html: str) -> dict:
    return json.loads(re.search(r'<script type="importmap">(.*?)</script>', html, re.S).group(1))["imports"]


def test_ui_is_served_by_default_with_its_vendored_modules():
    c = App()
    page = c.get("/ui/")
    assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
    assert c.get("/ui", follow_redirects=False).headers["location"].endswith("/ui/")
    targets = importmap(page.text)
    assert set(targets) == {"three", "three/addons/", "@msgpack/msgpack"}
    for name, url in targets.items():
        assert url.startswith("/ui/vendor/"), (name, url)
    three = c.get(targets["three"])
    assert three.status_code == 200 and "REVISION" in three.text
    for addon in ("controls/OrbitControls.js", "loaders/GLTFLoader.js", "loaders/OBJLoader.js",
                  "loaders/PLYLoader.js", "loaders/STLLoader.js", "utils/BufferGeometryUtils.js"):
        assert c.get(targets["three/addons/"] + addon).status_code == 200, addon
    assert c.get(targets["@msgpack/msgpack"]).status_code == 200
    for licence in ("three/LICENSE", "msgpack/LICENSE"):
        assert c.get(f"/ui/vendor/{licence}").status_code == 200, licence


def test_every_module_import_resolves_under_ui():
    """Each import of the console's own modules is relative or a name of the import map, and
    every relative one is a file served under /ui."""
    c = App()
    names = set(importmap(c.get("/ui/").text))
    modules = sorted((UI_DIR / "js").rglob("*.js"))
    assert modules
    for path in modules:
        for spec in re.findall(r'^import .*? from "([^"]+)";', path.read_text(), re.M):
            if spec.startswith("."):
                url = "/ui/" + (path.parent / spec).resolve().relative_to(UI_DIR).as_posix()
                assert c.get(url).status_code == 200, (path, spec)
            else:
                assert spec in names or any(spec.startswith(n) for n in names if n.endswith("/")), (path, spec)
    for path in [UI_DIR / "index.html", *modules]:
        assert not re.search(r"https?://", path.read_text()), path


def test_setting_off_answers_404(monkeypatch):
    c = App(ui=False)
    for path in ("/ui/", "/ui/index.html", "/ui/js/app.js"):
        r = c.get(path)
        assert r.status_code == 404, path
        assert r.json()["error"]["code"] == "not_found"
    monkeypatch.setenv("SHAPEDB_UI", "false")
    assert Settings().ui is False
    monkeypatch.setenv("SHAPEDB_UI", "true")
    assert Settings().ui is True


def test_missing_file_is_the_typed_404():
    r = App().get("/ui/no-such-file.js")
    assert r.status_code == 404 and r.json()["error"]["code"] == "not_found"
