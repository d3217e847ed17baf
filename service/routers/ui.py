"""``/ui``: the web console, static files of the service package (service/ui, docs/console.md).

A Starlette ``StaticFiles`` mount, not a router: the console is a client of the public routes
and adds none. ``/ui`` redirects to ``/ui/``, which serves ``index.html``; a missing file is the
typed 404 ``not_found``.
"""

from __future__ import annotations

from pathlib import Path

from fastapi import FastAPI
from fastapi.staticfiles import StaticFiles

#: The console's files, installed with the ``service`` package (pyproject.toml, package-data).
UI_DIR = Path(__file__).resolve().parents[1] / "ui"


def mount_ui(app: FastAPI) -> None:
    """Serve :data:`UI_DIR` at ``/ui`` (``html=True``: a directory answers its ``index.html``)."""
    app.mount("/ui", StaticFiles(directory=UI_DIR, html=True), name="ui")
