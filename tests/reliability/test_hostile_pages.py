"""Pages that no name can break: hostile folder, model, report and title strings in headless chromium.

Each page must render (its scripting object becomes ready), show the hostile text as text,
run none of it (``window.__pwned`` stays undefined) and report no Content-Security-Policy
violation (our own inline scripts are allowed by hash, nothing else).
"""

from __future__ import annotations

import dataclasses
import json
import re
import sys
from pathlib import Path

import numpy as np
import pytest

from anatoface.viewer.browser import CHROMIUM_ARGS, find_chromium
from anatoface.viewer.html import json_block

from .hostile import HOSTILE_NAMES

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "viewer"))
from viewer_testdata import JAMES, make_model_dir  # noqa: E402

CHROMIUM = find_chromium() or Path("/usr/bin/chromium")
try:
    from playwright.sync_api import sync_playwright
except ImportError:  # pragma: no cover - depends on the machine
    sync_playwright = None



def browser_only(fn):
    """Marks of a test that drives chromium (skipped where there is none)."""
    for mark in (pytest.mark.browser, pytest.mark.slow,
                 pytest.mark.skipif(sync_playwright is None, reason="playwright is not installed"),
                 pytest.mark.skipif(not CHROMIUM.is_file(), reason=f"no chromium at {CHROMIUM}")):
        fn = mark(fn)
    return fn


#: listens for CSP violations before any script of the page runs
_WATCH = ("window.__csp = []; document.addEventListener('securitypolicyviolation', "
          "(e) => window.__csp.push(e.violatedDirective + ' ' + e.blockedURI));")


@pytest.mark.parametrize("name", HOSTILE_NAMES)
def test_the_data_block_survives_any_string(name):
    data = {"title": name, "nested": {name: [name]}}
    block = json_block(data)
    assert "<" not in block and ">" not in block and "&" not in block
    assert "\u2028" not in block and "\u2029" not in block
    assert json.loads(block) == data


def test_the_page_carries_a_csp_that_allows_only_its_own_scripts():
    from anatoface.viewer.html import html_page

    page = html_page({"title": HOSTILE_NAMES[0]}, title=HOSTILE_NAMES[1], script="viewer.js", hint="h")
    csp = re.search(r'<meta http-equiv="Content-Security-Policy" content="([^"]+)">', page).group(1)
    assert "default-src 'none'" in csp and "unsafe-inline" not in csp.split("script-src")[1].split(";")[0]
    assert len(re.findall(r"'sha256-[A-Za-z0-9+/=]+'", csp)) == 3
    # exactly the four script elements we wrote: the data block and three scripts
    assert page.count("<script") == 4 and HOSTILE_NAMES[1] not in page


def _open(browser, page_file: Path, api: str) -> dict:
    page = browser.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.add_init_script(_WATCH)
    page.goto(page_file.as_uri(), timeout=120_000)
    page.wait_for_function(f"window.{api} && window.{api}.ready === true", timeout=120_000)
    out = page.evaluate("({pwned: window.__pwned, csp: window.__csp, title: document.title, "
                        "text: document.body.innerText, scripts: document.scripts.length})")
    page.close()
    out["errors"] = errors
    return out


@pytest.fixture(scope="module")
def browser():
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=str(CHROMIUM), args=list(CHROMIUM_ARGS))
        yield b
        b.close()


@browser_only
@pytest.mark.skipif(not JAMES.is_file(), reason="james scan not in ANATOFACE_DATA")
def test_viewer_with_hostile_folder_model_and_report_names(browser, tmp_path):
    from anatoface.model import ModelBundle
    from anatoface.viewer import write_page

    folder = tmp_path / ("<!--<script> " + HOSTILE_NAMES[2].replace("/", "_"))
    d = make_model_dir(folder, morphs=False)
    b = ModelBundle.load(d)
    report = dict(b.report or {})
    report[HOSTILE_NAMES[1]] = HOSTILE_NAMES[2]
    report["notes"] = {HOSTILE_NAMES[3]: HOSTILE_NAMES[4]}
    meta = {**(b.meta or {}), "name": HOSTILE_NAMES[0] + HOSTILE_NAMES[1]}
    dataclasses.replace(b, report=report, meta=meta).save(d / "model.npz")
    out = _open(browser, write_page(d), "__anatoface")
    assert out["pwned"] is None and out["csp"] == [] and out["errors"] == []
    assert out["scripts"] == 4
    assert HOSTILE_NAMES[0] in out["title"]
    assert "window.__pwned=1" in out["text"]  # shown as text in the report panel


@browser_only
def test_landmark_page_with_a_hostile_title(browser, tmp_path):
    from anatoface.viewer.picker import build_picker_page
    from anatoface.viewer.scene import ScanMesh

    g = np.stack(np.meshgrid(np.linspace(-50, 50, 21), np.linspace(-60, 60, 25)), -1).reshape(-1, 2)
    v = np.c_[g, 5 * np.cos(g[:, 0] / 40)]
    i = np.arange(21 * 25).reshape(25, 21)
    a, bb, c, dd = i[:-1, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, :-1].ravel(), i[1:, 1:].ravel()
    scan = ScanMesh(v, np.r_[np.c_[a, bb, dd], np.c_[a, dd, c]])
    p = tmp_path / "picker.html"
    p.write_text(build_picker_page(scan, title="".join(HOSTILE_NAMES), reference=False), encoding="utf-8")
    out = _open(browser, p, "__anatoface_picker")
    assert out["pwned"] is None and out["csp"] == [] and out["errors"] == []
    assert HOSTILE_NAMES[0] in out["title"]


def _sheet() -> tuple[np.ndarray, np.ndarray]:
    """A gently curved 100 x 120 mm sheet (a face-sized scan)."""
    g = np.stack(np.meshgrid(np.linspace(-50, 50, 21), np.linspace(-60, 60, 25)), -1).reshape(-1, 2)
    v = np.c_[g, 5 * np.cos(g[:, 0] / 40)]
    i = np.arange(21 * 25).reshape(25, 21)
    a, bb, c, dd = i[:-1, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, :-1].ravel(), i[1:, 1:].ravel()
    return v, np.r_[np.c_[a, bb, dd], np.c_[a, dd, c]]


@browser_only
def test_landmark_pages_of_scans_with_hostile_file_material_and_comment_names(browser, tmp_path):
    """Through the readers: an OBJ whose file, folder and material names are hostile, and a PLY whose
    header comment is, each made into the landmark page: it renders and runs none of it."""
    from anatoface.viewer.picker import write_picker_page

    v, f = _sheet()
    folder = tmp_path / ("<!--<script> " + HOSTILE_NAMES[2].replace("/", "_"))
    folder.mkdir()
    material = "m" + "".join(c for c in HOSTILE_NAMES[0] if not c.isspace())
    obj = folder / (HOSTILE_NAMES[1].replace("/", "_") + ".obj")
    (folder / "a.mtl").write_text(f"newmtl {material}\nKd 0.8 0.7 0.6\n", encoding="utf-8")
    lines = ["mtllib a.mtl", f"usemtl {material}"] + [f"v {x:.4f} {y:.4f} {z:.4f}" for x, y, z in v]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in f]
    obj.write_text("\n".join(lines) + "\n", encoding="utf-8")
    ply = folder / "comment.ply"
    comment = " ".join(HOSTILE_NAMES[0].split())
    header = ["ply", "format ascii 1.0", f"comment {comment}", f"element vertex {len(v)}",
              "property float x", "property float y", "property float z", f"element face {len(f)}",
              "property list uchar int vertex_indices", "end_header"]
    body = [f"{x:.4f} {y:.4f} {z:.4f}" for x, y, z in v] + [f"3 {a} {b} {c}" for a, b, c in f]
    ply.write_text("\n".join(header + body) + "\n", encoding="utf-8")
    for scan in (obj, ply):
        page = tmp_path / f"{scan.suffix[1:]}.html"
        write_picker_page(scan, page, units="mm")
        out = _open(browser, page, "__anatoface_picker")
        assert out["pwned"] is None and out["csp"] == [] and out["errors"] == [], scan.suffix
        assert out["scripts"] == 4, scan.suffix
