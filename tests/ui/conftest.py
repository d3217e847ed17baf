"""The console's browser tests: one live server on a copy of the tiny database, one browser."""

from __future__ import annotations

import pytest

from tests.liveserver import Server
from tests.service.support import make_root
from tests.ui.browser import chromium, console_errors, require_browser


@pytest.fixture(scope="session")
def live(tmp_path_factory):
    """``shapedb serve`` on a copy of the tiny database (no admin token: the console needs none)."""
    root, db = make_root(tmp_path_factory.mktemp("ui"))
    with Server(db, root, token=None) as server:
        yield server


@pytest.fixture(scope="session")
def api(live):
    with live.client() as client:
        yield client


@pytest.fixture(scope="session")
def driver():
    require_browser()
    d = chromium()
    yield d
    d.quit()


@pytest.fixture
def browser(driver, live):
    """The session's browser, its console log emptied; after the test, it must hold no error."""
    console_errors(driver)
    yield driver
    errors = console_errors(driver)
    assert errors == [], f"the console logged errors: {errors}"
    fetched = driver.execute_script("return performance.getEntriesByType('resource').map((e) => e.name)")
    elsewhere = [u for u in fetched if not u.startswith((live.url + "/", "data:", "blob:"))]
    assert elsewhere == [], f"the page fetched from elsewhere than the service: {elsewhere}"
