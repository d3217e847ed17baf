"""The web console (/ui, docs/console.md) in headless Chromium against a live server on the tiny
database: each page loads with no console error and shows what the public API answers for the
same request; a mesh file dropped on the Match page (OBJ, STL, PLY, GLB) is answered by the entry
the API answers for the same bytes.

Screenshots: ``SHAPEDB_UI_SCREENSHOTS=1`` writes them to docs/console/ (the README's), else to
the test's temporary directory.
"""

from __future__ import annotations

import base64
import io
import os
import time
from pathlib import Path

import numpy as np
import pytest
import trimesh
from PIL import Image
from selenium.webdriver.common.by import By
from selenium.webdriver.support import expected_conditions as EC
from selenium.webdriver.support.ui import Select, WebDriverWait

from tests.liveserver import REPO

MESHES = REPO / "tests" / "fixtures" / "meshes"
TYPES = {"obj": "model/obj", "stl": "model/stl", "ply": "model/x-ply", "glb": "model/gltf-binary"}
WAIT = 60.0


@pytest.fixture(scope="module")
def shots(tmp_path_factory) -> Path:
    if os.environ.get("SHAPEDB_UI_SCREENSHOTS") == "1":
        out = REPO / "docs" / "console"
        out.mkdir(exist_ok=True)
        return out
    return tmp_path_factory.mktemp("shots")


def open_page(browser, live, page: str):
    """Load ``/ui/#/<page>`` and wait until the page has its data (``body[data-ready]``)."""
    browser.get("about:blank")  # a fresh document each time (a new hash alone would not reload)
    browser.get(f"{live.url}/ui/#/{page}")
    WebDriverWait(browser, WAIT).until(lambda d: d.find_element(By.TAG_NAME, "body").get_attribute("data-ready"))
    assert browser.find_element(By.TAG_NAME, "body").get_attribute("data-ready") != "error", \
        browser.find_element(By.ID, "page").text


def text(browser, element_id: str) -> str:
    return browser.find_element(By.ID, element_id).text


def pixels(browser, element_id: str) -> np.ndarray:
    """(h, w, 3) int32: the element's screenshot."""
    png = browser.find_element(By.ID, element_id).screenshot_as_png
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int32)


def drawn(browser, element_id: str) -> float:
    """The fraction of the element's screenshot pixels that are not the white background."""
    return float(np.mean(np.abs(pixels(browser, element_id) - 255).sum(axis=2) > 30))


def changed(a: np.ndarray, b: np.ndarray) -> float:
    """The fraction of pixels that differ between two screenshots."""
    return float(np.mean(np.abs(a - b).sum(axis=2) > 30))


def mesh_file(kind: str) -> tuple[str, bytes]:
    """(file name, bytes) of a query file of format ``kind``: a fixture, or for PLY and GLB a
    fixture rewritten in that format by trimesh."""
    if kind == "obj":
        return "bunny.obj", (MESHES / "bunny.obj").read_bytes()
    if kind == "stl":
        return "xarm6_link6.stl", (MESHES / "xarm6_link6.stl").read_bytes()
    mesh = trimesh.load(MESHES / "kuka_finger_base.stl", process=False)
    return f"kuka_finger_base.{kind}", mesh.export(file_type=kind)


def api_match(api, name: str, data: bytes, **options) -> dict:
    r = api.post("/v1/match", content=data, params={"include_physics": "false", **options},
                 headers={"Content-Type": TYPES[name.rsplit(".", 1)[1]]})
    assert r.status_code == 200, r.text
    return r.json()


def drop(browser, name: str, data: bytes):
    """A drop event carrying the file on the Match page's drop zone (as a dragged file)."""
    browser.execute_script("""
        const [name, b64] = arguments;
        const bytes = Uint8Array.from(atob(b64), (c) => c.charCodeAt(0));
        const transfer = new DataTransfer();
        transfer.items.add(new File([bytes], name));
        const zone = document.getElementById("match-drop");
        zone.dispatchEvent(new DragEvent("dragover", {dataTransfer: transfer, bubbles: true, cancelable: true}));
        zone.dispatchEvent(new DragEvent("drop", {dataTransfer: transfer, bubbles: true, cancelable: true}));
    """, name, base64.b64encode(data).decode())


def wait_result(browser) -> str:
    WebDriverWait(browser, WAIT).until(
        lambda d: d.find_element(By.ID, "match-result").get_attribute("data-state") in ("done", "error"))
    result = browser.find_element(By.ID, "match-result")
    assert result.get_attribute("data-state") == "done", result.text
    return result.text


def shown_ids(browser) -> list[str]:
    WebDriverWait(browser, WAIT).until(lambda d: d.find_element(By.TAG_NAME, "body").get_attribute("data-ready"))
    return [a.text for a in browser.find_elements(By.CSS_SELECTOR, "#entries-table a.entry-link")]


def rerender(browser, action):
    """Run ``action`` (a change of the Entries page's filters) and wait until the page is drawn
    again: the old table gone, the new page's data in."""
    old = browser.find_element(By.ID, "entries-table")
    action()
    WebDriverWait(browser, WAIT).until(EC.staleness_of(old))
    WebDriverWait(browser, WAIT).until(lambda d: d.find_element(By.TAG_NAME, "body").get_attribute("data-ready"))


def param_labels(browser) -> list[str]:
    """The parameter names of the Entries page's range inputs, in order."""
    return [label.text.split()[0] for label in browser.find_elements(By.CSS_SELECTOR, "#param-filters label")]


def test_database_page_shows_info(browser, live, api, shots):
    open_page(browser, live, "database")
    info = api.get("/v1/info").json()
    assert text(browser, "db-name") == info["database"]["name"]
    assert text(browser, "db-version") == info["database"]["version"]
    assert text(browser, "db-entries") == f"{info['entries']:,}"
    families = browser.find_elements(By.CSS_SELECTOR, "#db-families tbody tr")
    assert [r.find_element(By.TAG_NAME, "td").text for r in families] == list(info["manifest"]["families"])
    metrics = api.get("/metrics").text
    loads = next(line for line in metrics.splitlines() if line.startswith("shapedb_database_swaps_total "))
    assert float(text(browser, "db-loads")) == float(loads.split()[1])
    browser.save_screenshot(str(shots / "database.png"))


def test_entries_page_lists_the_api_page_and_filters_by_family(browser, live, api, shots):
    open_page(browser, live, "entries")
    first = api.get("/v1/entries", params={"limit": 25}).json()
    assert shown_ids(browser) == [str(e["entry_id"]) for e in first["entries"]]
    assert text(browser, "entries-total") == str(first["total"])
    browser.save_screenshot(str(shots / "entries.png"))
    family = list(api.get("/v1/info").json()["manifest"]["families"])[-1]
    Select(browser.find_element(By.ID, "family-filter")).select_by_value(family)
    want = api.get("/v1/entries", params={"limit": 25, "family": family}).json()
    WebDriverWait(browser, WAIT).until(lambda d: text(d, "entries-total") == str(want["total"]))
    rows = browser.find_elements(By.CSS_SELECTOR, "#entries-table tbody tr")
    assert {r.find_elements(By.TAG_NAME, "td")[2].text for r in rows} == {family}
    assert shown_ids(browser) == [str(e["entry_id"]) for e in want["entries"]]
    # every family, a range of tets and of lowest frequencies: the rows the API answers
    tets = sorted(e["counts"]["tets"] for e in first["entries"])
    listed = api.get("/v1/entries", params={"limit": 25, "arrays": "lists"}).json()["entries"]
    hz = sorted(e["frequencies_hz"][0] for e in listed)
    ranges = {"min_tets": tets[2], "max_tets": tets[-3], "min_hz": round(hz[1], 1), "max_hz": round(hz[-2], 1)}
    Select(browser.find_element(By.ID, "family-filter")).select_by_value("")
    WebDriverWait(browser, WAIT).until(lambda d: text(d, "entries-total") == str(first["total"]))
    for name, value in ranges.items():
        field = browser.find_element(By.ID, f"filter-{name}")
        field.clear()
        field.send_keys(str(value))
    browser.find_element(By.ID, "filter-apply").click()
    want = api.get("/v1/entries", params={"limit": 25, **ranges}).json()
    assert 0 < want["total"] < first["total"]
    WebDriverWait(browser, WAIT).until(lambda d: text(d, "entries-total") == str(want["total"]))
    assert shown_ids(browser) == [str(e["entry_id"]) for e in want["entries"]]


def test_entries_page_filters_by_the_family_parameters(browser, live, api):
    info = api.get("/v1/info").json()
    family = next(f for f, v in info["manifest"]["families"].items() if len(v["params"]) >= 2)
    of_family = api.get("/v1/entries", params={"family": family, "limit": 1000}).json()["entries"]
    names = list(info["manifest"]["families"][family]["params"])
    assert {k for e in of_family for k in e["params"]} == set(names)
    open_page(browser, live, "entries")
    assert browser.find_elements(By.CSS_SELECTOR, "#param-filters input") == []  # no family, no parameters
    rerender(browser, lambda: Select(browser.find_element(By.ID, "family-filter")).select_by_value(family))
    assert param_labels(browser) == names
    # a two-sided range of the first parameter, an upper bound of the second
    first = sorted({e["params"][names[0]] for e in of_family})
    second = sorted({e["params"][names[1]] for e in of_family})
    bounds = {f"param-{names[0]}-min": first[1], f"param-{names[0]}-max": first[-2],
              f"param-{names[1]}-max": second[len(second) // 2]}
    for field_id, value in bounds.items():
        field = browser.find_element(By.ID, f"filter-{field_id}")
        field.clear()
        field.send_keys(repr(value))
    rerender(browser, browser.find_element(By.ID, "filter-apply").click)
    specs = [f"{names[0]}:{first[1]!r}:{first[-2]!r}", f"{names[1]}::{second[len(second) // 2]!r}"]
    want = api.get("/v1/entries", params={"limit": 25, "family": family, "param": specs}).json()
    assert 0 < want["total"] < len(of_family)
    assert text(browser, "entries-total") == str(want["total"])
    assert shown_ids(browser) == [str(e["entry_id"]) for e in want["entries"]]
    assert browser.find_element(By.ID, f"filter-param-{names[0]}-min").get_attribute("value") == repr(first[1])
    # another family: its own parameters, none of the old ranges
    other = next(f for f, v in info["manifest"]["families"].items() if v["params"] != names)
    rerender(browser, lambda: Select(browser.find_element(By.ID, "family-filter")).select_by_value(other))
    want = api.get("/v1/entries", params={"limit": 25, "family": other}).json()
    assert text(browser, "entries-total") == str(want["total"])
    assert param_labels(browser) == list(info["manifest"]["families"][other]["params"])
    assert shown_ids(browser) == [str(e["entry_id"]) for e in want["entries"]]


def test_entry_view_draws_the_parts_and_animates_each_mode(browser, live, api, shots):
    entry_id = api.get("/v1/entries", params={"limit": 1, "offset": 3}).json()["entries"][0]["entry_id"]
    meta = api.get(f"/v1/entries/{entry_id}", params={"arrays": "lists"}).json()["meta"]
    open_page(browser, live, f"entries/{entry_id}")
    assert text(browser, "entry-id") == str(entry_id)
    assert drawn(browser, "entry-viewer") > 0.01
    for box in ("show-tets", "show-pieces", "show-primitives"):
        before = pixels(browser, "entry-viewer")
        browser.find_element(By.ID, box).click()
        time.sleep(0.2)
        assert changed(before, pixels(browser, "entry-viewer")) > 0.002, box
    rest = pixels(browser, "entry-viewer")
    time.sleep(0.3)
    assert changed(rest, pixels(browser, "entry-viewer")) == 0.0  # at rest, nothing moves
    buttons = browser.find_elements(By.CSS_SELECTOR, "#modes button.mode")
    assert len(buttons) == len(meta["frequencies_hz"])
    buttons[0].click()
    first = pixels(browser, "entry-viewer")
    moved = []
    for _ in range(3):
        time.sleep(0.25)
        moved.append(changed(first, pixels(browser, "entry-viewer")))
    assert max(moved) > 0.002  # the mode moves the drawing
    label = text(browser, "mode-label")
    assert label.startswith("mode 1: ")
    assert float(label.split()[2]) == pytest.approx(meta["frequencies_hz"][0], rel=1e-3)
    browser.find_element(By.ID, "sound-play").click()
    audio = "const a = document.getElementById('sound-audio'); "
    WebDriverWait(browser, WAIT).until(lambda d: d.execute_script(audio + "return a.readyState >= 1 || a.error"))
    assert browser.execute_script(audio + "return a.error") is None
    browser.save_screenshot(str(shots / "entry.png"))


@pytest.mark.parametrize("kind", ["obj", "stl", "ply", "glb"])
def test_dropped_file_is_answered_by_the_api_entry(browser, live, api, shots, kind):
    name, data = mesh_file(kind)
    want = api_match(api, name, data, k=5, frame="query")
    open_page(browser, live, "match")
    drop(browser, name, data)
    wait_result(browser)
    assert text(browser, "match-entry-id") == str(want["entry_id"])
    hits = [a.text for a in browser.find_elements(By.CSS_SELECTOR, "#match-hits a.hit")]
    assert hits == [str(h["entry_id"]) for h in want["hits"]]
    assert float(text(browser, "match-distance")) == pytest.approx(want["distance"], rel=1e-3)
    assert 0.0 < float(text(browser, "match-iou")) <= 1.0
    volume = browser.find_elements(By.CSS_SELECTOR, "#match-mass tbody tr")[0].find_elements(By.TAG_NAME, "td")
    assert float(volume[1].text) == pytest.approx(want["query_mass"]["volume"], rel=1e-3)
    assert drawn(browser, "match-viewer") > 0.01
    if kind == "stl":
        browser.save_screenshot(str(shots / "match.png"))


def test_sample_is_answered_by_the_api_entry(browser, live, api):
    open_page(browser, live, "match")
    sample = browser.find_element(By.CSS_SELECTOR, "button.sample")
    name = sample.get_attribute("data-sample")
    sample.click()
    wait_result(browser)
    data = (REPO / "service" / "ui" / "samples" / name).read_bytes()
    assert text(browser, "match-entry-id") == str(api_match(api, name, data)["entry_id"])
    assert EC.element_to_be_clickable((By.ID, "sound-play"))(browser)
