"""The viewer page in a real headless browser (Debian's chromium driven by Playwright).

Loads the generated page from disk (file://), checks the WebGL canvas shows a head,
that toggles, sliders and views change the picture, and that nothing is logged as an
error. Screenshots go to ``$ANATOFACE_ARTIFACTS/viewer`` when that is set, else to
pytest's temporary folder.
"""

from __future__ import annotations

import io
import json
import os
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from viewer_testdata import JAMES, make_model_dir

from anatoface.viewer.browser import BENIGN_CONSOLE, CHROMIUM_ARGS, find_chromium

CHROMIUM = find_chromium() or Path("/usr/bin/chromium")

try:
    from playwright.sync_api import sync_playwright
except ImportError:  # pragma: no cover - depends on the machine
    sync_playwright = None

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(sync_playwright is None, reason="playwright is not installed (pip install playwright)"),
    pytest.mark.skipif(not CHROMIUM.is_file(), reason=f"no chromium at {CHROMIUM} (apt-get install chromium)"),
    pytest.mark.skipif(not JAMES.is_file(), reason="james scan not in ANATOFACE_DATA"),
]

@pytest.fixture(scope="module")
def artifacts(tmp_path_factory) -> Path:
    base = os.environ.get("ANATOFACE_ARTIFACTS")
    d = Path(base) / "viewer" if base else tmp_path_factory.mktemp("viewer-shots")
    d.mkdir(parents=True, exist_ok=True)
    return d


@pytest.fixture(scope="module")
def page_file(tmp_path_factory) -> Path:
    from anatoface.viewer import load_scan, write_page

    d = make_model_dir(tmp_path_factory.mktemp("model") / "james", skull=True)
    return write_page(d, scan=load_scan(JAMES))  # a model's own scan path outside its folder is not opened


@pytest.fixture(scope="module")
def browser():
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=str(CHROMIUM), args=list(CHROMIUM_ARGS))
        yield b
        b.close()


class Page:
    """A loaded viewer page with its console log."""

    def __init__(self, browser, path: Path, shots: Path, api: str = "__anatoface"):
        self.api = api
        self.page = browser.new_page(viewport={"width": 1200, "height": 760})
        self.messages: list[tuple[str, str]] = []
        self.page.on("console", lambda m: self.messages.append((m.type, m.text)))
        self.page.on("pageerror", lambda e: self.messages.append(("pageerror", str(e))))
        self.page.goto(path.resolve().as_uri(), timeout=60_000)  # as the ready wait: a loaded machine takes > 30 s
        self.page.wait_for_function(f"window.{api} && window.{api}.ready === true", timeout=60_000)
        self.shots = shots

    def js(self, expr: str):
        return self.page.evaluate(expr)

    def canvas(self, name: str | None = None) -> np.ndarray:
        png = self.page.locator("#canvas").screenshot()
        if name:
            (self.shots / f"{name}.png").write_bytes(png)
        return np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(np.int16)

    def errors(self) -> list[str]:
        bad = [f"{t}: {m}" for t, m in self.messages
               if t in ("error", "pageerror") and not any(b in m for b in BENIGN_CONSOLE)]
        return bad + [f"page: {e}" for e in self.js(f"window.{self.api}.errors")]


def _changed(a: np.ndarray, b: np.ndarray) -> float:
    """Number of pixels that differ noticeably."""
    return float((np.abs(a - b).sum(axis=2) > 24).sum())


@pytest.fixture(scope="module")
def viewer(browser, page_file, artifacts):
    p = Page(browser, page_file, artifacts)
    yield p
    p.page.close()


def test_canvas_shows_the_head_without_errors(viewer):
    img = viewer.canvas("01_default")
    bg = img[2, 2]
    fg = np.abs(img - bg).sum(axis=2) > 30
    assert 0.05 < fg.mean() < 0.9, f"foreground fraction {fg.mean():.3f}"
    assert img[fg].std(axis=0).mean() > 10, "the head is drawn in a single flat colour"
    layers = viewer.js("window.__anatoface.layers()")
    for name in ("skin", "scan", "landmarks_scan", "landmarks_model", "residuals", "skull",
                 "muscles_linear", "muscles_sheet", "muscles_sphincter", "holes", "error_colours"):
        assert name in layers
    assert viewer.errors() == []


@pytest.mark.parametrize("layer", ["scan", "skin", "landmarks_model", "error_colours", "holes", "skull",
                                   "muscles_linear", "muscles_sheet", "muscles_sphincter"])
def test_toggling_a_layer_changes_the_image(viewer, layer):
    before = viewer.canvas()
    was = viewer.js(f"window.__anatoface.state()['{layer}']")
    viewer.js(f"window.__anatoface.toggle('{layer}', {str(not was).lower()})")
    after = viewer.canvas(f"02_toggle_{layer}")
    viewer.js(f"window.__anatoface.toggle('{layer}', {str(was).lower()})")
    back = viewer.canvas()
    assert _changed(before, after) > 100, f"toggling {layer} did not change the picture"
    assert _changed(before, back) < 20, f"toggling {layer} back did not restore the picture"
    assert viewer.errors() == []


def test_opacity_morph_slider_and_views(viewer):
    base = viewer.canvas()
    viewer.js("window.__anatoface.setOpacity('scan', 1.0)")
    assert _changed(base, viewer.canvas("03_scan_opaque")) > 5000
    viewer.js("window.__anatoface.setOpacity('scan', 0.55)")
    assert "jaw_open" in viewer.js("window.__anatoface.morphs()")
    viewer.js("window.__anatoface.toggle('scan', false)")
    closed = viewer.canvas()
    viewer.js("window.__anatoface.setMorph('jaw_open', 1.0)")
    opened = viewer.canvas("04_jaw_open")
    viewer.js("window.__anatoface.setMorph('jaw_open', 0.0)")
    assert _changed(closed, opened) > 1000
    viewer.js("window.__anatoface.view('right')")
    side = viewer.canvas("05_side")
    assert _changed(closed, side) > 20000
    viewer.js("window.__anatoface.toggle('side_by_side', true)")
    viewer.canvas("06_side_by_side")
    viewer.js("window.__anatoface.toggle('side_by_side', false)")
    viewer.js("window.__anatoface.toggle('scan', true)")
    viewer.js("window.__anatoface.view('front')")
    assert _changed(base, viewer.canvas()) < 20
    assert viewer.errors() == []


def test_panel_shows_report_and_controls(viewer):
    text = viewer.page.locator("#panel").inner_text()
    assert "landmark RMS (mm)" in text and "1.5" in text and "landmark_rms_mm" not in text  # labels for people
    assert "Expressions" in text and "jaw_open" in text
    cb = viewer.page.locator("#colorbar").inner_text()
    assert "mm" in cb and "interpolated" in cb
    # clicking a checkbox works like toggle()
    was = viewer.js("window.__anatoface.state().skull")
    viewer.page.locator("#layer-skull").click()
    assert viewer.js("window.__anatoface.state().skull") is (not was)
    viewer.page.locator("#layer-skull").click()
    assert viewer.js("window.__anatoface.state().skull") is was
    assert viewer.errors() == []


def test_state_in_the_url_fragment(viewer):
    viewer.js("window.__anatoface.apply('#skull=1&opacity.skin=0.4&muscles_sheet=on')")
    st = viewer.js("window.__anatoface.state()")
    assert st["skull"] and st["muscles_sheet"]
    viewer.canvas("08_state")
    viewer.js("window.__anatoface.apply('skull=0&opacity.skin=1&muscles_sheet=0')")
    assert viewer.errors() == []


def test_page_without_scan_or_extras(browser, tmp_path, artifacts):
    from anatoface.viewer import write_page

    d = make_model_dir(tmp_path / "bare", with_scan=False, muscles=False, morphs=False)
    p = Page(browser, write_page(d), artifacts)
    try:
        img = p.canvas("07_bare")
        assert (np.abs(img - img[2, 2]).sum(axis=2) > 30).mean() > 0.05
        assert "scan" not in p.js("window.__anatoface.layers()")
        assert p.errors() == []
    finally:
        p.page.close()


def test_cli_view_writes_page_and_screenshot(page_file, artifacts):
    """``anatoface view --screenshot --state`` end to end (own process: one Playwright per process)."""
    import subprocess
    import sys

    out = artifacts / "00_page.png"
    html = page_file.parent / "cli_view.html"
    r = subprocess.run([sys.executable, "-c", "from anatoface.cli import main; main()", "view",
                        str(page_file.parent), "--scan", str(JAMES), "-o", str(html), "--screenshot", str(out),
                        "--state", "side_by_side=1&opacity.scan=1&view=three_quarter&muscles_linear=1"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert html.is_file() and "page console error" not in r.stderr
    img = np.asarray(Image.open(out).convert("RGB"))
    assert img.shape[2] == 3 and img.shape[0] > 500
    assert (np.abs(img[:, : img.shape[1] // 2].astype(int) - img[2, 2]).sum(axis=2) > 30).mean() > 0.05


def test_a_page_that_does_not_load_in_time_is_one_error_and_no_picture(page_file, tmp_path):
    """``screenshot_page`` with a wait too short for the page: an ``InputError`` that says so, no PNG."""
    import subprocess
    import sys

    png = tmp_path / "never.png"
    code = ("import sys; from anatoface.errors import InputError; from anatoface.viewer.browser import screenshot_page\n"
            "try:\n    screenshot_page(sys.argv[1], sys.argv[2], timeout_s=0.001)\n"
            "except InputError as e:\n    print('InputError:', e); sys.exit(3)\n")
    r = subprocess.run([sys.executable, "-c", code, str(page_file), str(png)], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 3, r.stdout + r.stderr
    assert "did not finish loading within 0.001 s" in r.stdout and "Traceback" not in r.stderr
    assert list(tmp_path.iterdir()) == []


def test_cli_view_screenshot_at_a_size_without_the_panel(page_file, artifacts):
    """``view --screenshot --size 640x400 --no-panel``: a 640x400 picture, the head in its middle (no panel)."""
    import subprocess
    import sys

    shots = {}
    for name, opts in (("panel", []), ("no_panel", ["--no-panel"])):
        out = artifacts / f"00_size_{name}.png"
        r = subprocess.run([sys.executable, "-c", "from anatoface.cli import main; main()", "view",
                            str(page_file.parent), "--scan", str(JAMES), "-o", str(page_file.parent / f"{name}.html"),
                            "--screenshot", str(out), "--size", "640x400", "-q", *opts],
                           capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr
        shots[name] = np.asarray(Image.open(out).convert("RGB")).astype(int)
    for name, img in shots.items():
        assert img.shape == (400, 640, 3), (name, img.shape)
    # the head (pixels unlike the background), above the colour scale: centred in what the panel leaves
    centre = {}
    for name, img in shots.items():
        fg = np.abs(img[:280] - img[2, 2]).sum(axis=2) > 30
        if name == "panel":
            fg = fg[:, :640 - 300]  # the 300-pixel panel on the right
        centre[name] = np.nonzero(fg)[1].mean()
    assert abs(centre["no_panel"] - 320) < 40 and abs(centre["panel"] - 170) < 40, centre


def test_landmark_picker_places_on_the_surface_and_exports_in_file_units(browser, tmp_path, artifacts):
    """Clicking on the scan places the selected landmark on its surface and selects the next open one;
    the exported JSON is in the scan file's units and reads back as fit landmarks."""
    from scipy.spatial import cKDTree

    from anatoface.io import read_scan
    from anatoface.io.landmarks import load_landmarks_for_fit
    from anatoface.viewer.picker import build_picker_page
    from anatoface.viewer.scene import as_scan_mesh

    scan = as_scan_mesh(read_scan(JAMES))
    start = {"exocanthion_R": scan.vertices[100], "gnathion": scan.vertices[200]}
    page = tmp_path / "pick.html"
    page.write_text(build_picker_page(scan, start=start, guesses={"nasion": scan.vertices[300]},
                                      detected={"labiale_superius": scan.vertices[350]},
                                      file_scale=10.0, title="james"))
    p = Page(browser, page, artifacts, api="__anatoface_picker")
    try:
        pick = "window.__anatoface_picker"
        assert p.js(f"{pick}.selected()") == "glabella"          # the first one not placed
        assert p.js(f"{pick}.select('pronasale')") == "pronasale"
        hit = np.array(p.js(f"{pick}.pickAt(0.5, 0.45)"))
        assert hit.shape == (3,)
        assert cKDTree(scan.vertices).query(hit)[0] < 3.0        # on the surface (james' edges are ~2 mm)
        assert p.js(f"{pick}.selected()") == "subnasale"
        assert p.js(f"{pick}.pickAt(0.01, 0.01)") is None        # background: nothing placed
        assert p.page.locator("#counter").inner_text() == "3 of 23 placed, 1 detected, 1 guessed"
        p.page.locator("#canvas").screenshot(path=str(artifacts / "picker.png"))
        inset = np.asarray(Image.open(io.BytesIO(p.page.locator("#reference").screenshot())).convert("RGB")).astype(int)
        assert (np.abs(inset - inset[2, 2]).sum(axis=2) > 30).mean() > 0.1   # the prototype is drawn
        exported = json.loads(p.js(f"{pick}.json()"))
        assert set(exported) == {"exocanthion_R", "gnathion", "nasion", "pronasale", "labiale_superius"}
        assert np.allclose(exported["pronasale"], hit / 10.0, atol=1e-5)   # cm, the file's units
        (tmp_path / "lm.json").write_text(json.dumps(exported))
        back = load_landmarks_for_fit(tmp_path / "lm.json", units="cm")
        assert np.allclose(back["gnathion"], scan.vertices[200], atol=1e-4)
        # the 3D Slicer export: the same points, in the scan file's coordinate system (james declares none: LPS)
        (tmp_path / "lm.mrk.json").write_text(p.js(f"{pick}.slicer()"))
        doc = json.loads((tmp_path / "lm.mrk.json").read_text())
        assert doc["markups"][0]["coordinateSystem"] == "LPS"
        from anatoface.io import read_landmarks

        slicer = read_landmarks(tmp_path / "lm.mrk.json")
        assert set(slicer) == set(exported)
        assert all(np.allclose(slicer[k], exported[k]) for k in exported)
        p.js(f"{pick}.remove('nasion')")
        assert "nasion" not in json.loads(p.js(f"{pick}.json()"))
        with p.page.expect_download() as d:
            p.page.click("#download")
        assert d.value.suggested_filename == "landmarks.json"
        with p.page.expect_download() as d:
            p.page.click("#download-slicer")
        assert d.value.suggested_filename == "landmarks.mrk.json"
        assert p.errors() == []
    finally:
        p.page.close()


def test_cli_landmarks_writes_page_and_screenshot(tmp_path, artifacts):
    """``anatoface landmarks --start --select --screenshot`` end to end (own process, like the view command)."""
    import subprocess
    import sys

    from anatoface.io import write_landmarks_json

    write_landmarks_json(tmp_path / "start.json", {"pronasale": [0.0, 0.0, 0.0]})
    html, shot = tmp_path / "pick.html", artifacts / "landmarks_cli.png"
    r = subprocess.run([sys.executable, "-c", "from anatoface.cli import main; main()", "landmarks", str(JAMES),
                        "-o", str(html), "--start", str(tmp_path / "start.json"), "--select", "gonion_R",
                        "--screenshot", str(shot)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    out = " ".join((r.stdout + r.stderr).split())
    assert "1 from start.json" in out and "page console error" not in out
    assert '"select":"gonion_R"' in html.read_text()
    img = np.asarray(Image.open(shot).convert("RGB"))
    assert img.shape[0] > 500 and (np.abs(img[:, : img.shape[1] // 2].astype(int) - img[2, 2]).sum(axis=2) > 30).mean() > 0.05


def test_detected_landmarks_are_their_own_layer(browser, artifacts, tmp_path):
    """Landmarks report.json marks as detected are drawn in their own (violet) layer, the rest as before."""
    from viewer_testdata import small_bundle

    from anatoface.viewer import build_page

    sources = {"a": {"source": "detected", "confidence": 0.9}, "b": {"source": "given", "confidence": None},
               "c": {"source": "detected", "confidence": 0.4}}
    path = tmp_path / "detected.html"
    path.write_text(build_page(small_bundle(report={"scan_to_model_mm": {"median": 1.0},
                                                    "landmark_sources": sources})))
    p = Page(browser, path, artifacts)
    try:
        layers = p.js("window.__anatoface.layers()")
        assert "landmarks_detected" in layers and "landmarks_scan" in layers
        before = p.canvas("10_detected_landmarks")
        p.js("window.__anatoface.toggle('landmarks_detected', false)")
        assert _changed(before, p.canvas()) > 20, "hiding the detected landmarks did not change the picture"
        assert p.errors() == []
    finally:
        p.page.close()
