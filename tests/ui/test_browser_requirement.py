"""Without Chromium or its driver the browser tests skip, saying what to run, except under
``CI=true``, where they fail (tests/ui/browser.py, ``require_browser``)."""

from __future__ import annotations

import pytest

from tests.ui import browser


@pytest.fixture
def no_browser(monkeypatch, tmp_path):
    monkeypatch.setattr(browser, "CHROMIUM", tmp_path / "no-chromium")
    monkeypatch.setattr(browser, "CHROMEDRIVER", tmp_path / "no-chromedriver")


def test_missing_browser_skips_outside_ci(no_browser, monkeypatch):
    monkeypatch.delenv("CI", raising=False)
    with pytest.raises(pytest.skip.Exception, match="install-test-tools.sh"):
        browser.require_browser()


def test_missing_browser_fails_in_ci(no_browser, monkeypatch):
    monkeypatch.setenv("CI", "true")
    with pytest.raises(pytest.fail.Exception, match="CI=true"):
        browser.require_browser()


def test_present_browser_passes(monkeypatch, tmp_path):
    for name in ("CHROMIUM", "CHROMEDRIVER"):
        path = tmp_path / name
        path.touch()
        monkeypatch.setattr(browser, name, path)
    monkeypatch.setenv("CI", "true")
    browser.require_browser()
