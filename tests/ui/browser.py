"""Headless Chromium (Debian's ``chromium`` and ``chromium-driver``) driven by Selenium, for the
console's browser tests. Nothing is downloaded: the Service is given /usr/bin/chromedriver, so
Selenium Manager does not run.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

CHROMIUM = Path("/usr/bin/chromium")
CHROMEDRIVER = Path("/usr/bin/chromedriver")
#: Window size of every page (the screenshots of docs/console/ are taken at it).
WINDOW = (1400, 1200)


def require_browser() -> None:
    """Skip when Chromium or its driver is missing (fail under ``CI=true``)."""
    missing = [str(p) for p in (CHROMIUM, CHROMEDRIVER) if not p.exists()]
    if not missing:
        return
    msg = f"no {', '.join(missing)}: run bash tests/install-test-tools.sh chromium chromium-driver (as root)"
    if os.environ.get("CI", "").lower() == "true":
        pytest.fail(msg + "; CI=true: the browser tests must run")
    pytest.skip(msg)


def chromium():
    """A new headless Chromium session (selenium ``webdriver.Chrome``) that keeps the console log."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = str(CHROMIUM)
    for arg in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage", f"--window-size={WINDOW[0]},{WINDOW[1]}",
                "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--autoplay-policy=no-user-gesture-required",
                "--disable-background-networking", "--disable-component-update", "--no-first-run"):
        options.add_argument(arg)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    return webdriver.Chrome(service=Service(executable_path=str(CHROMEDRIVER)), options=options)


def console_errors(driver) -> list[dict]:
    """The console entries at level SEVERE since the last call (console.error, failed loads,
    uncaught exceptions)."""
    return [e for e in driver.get_log("browser") if e.get("level") == "SEVERE"]
