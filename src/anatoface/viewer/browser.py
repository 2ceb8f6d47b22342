"""Screenshots of the viewer page in a headless browser (optional: Playwright + a chromium binary).

Used by ``anatoface view --screenshot`` and the browser tests. Nothing is downloaded:
Playwright drives an installed chromium (Debian's ``/usr/bin/chromium`` by default,
or ``$ANATOFACE_CHROMIUM``); WebGL runs on SwiftShader, so no GPU is needed.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Sequence
from pathlib import Path

from ..errors import InputError
from ..fsutil import atomic_path

#: flags for a sandbox-less, GPU-less, offline machine (CI); WebGL falls back to SwiftShader
CHROMIUM_ARGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 "--use-angle=swiftshader", "--enable-unsafe-swiftshader")

#: console messages of SwiftShader that are performance notes, not page errors
BENIGN_CONSOLE = ("GPU stall due to ReadPixels", "GL Driver Message")


def find_chromium() -> Path | None:
    """The chromium binary to drive: ``$ANATOFACE_CHROMIUM``, ``/usr/bin/chromium`` or one on PATH."""
    env = os.environ.get("ANATOFACE_CHROMIUM")
    if env:
        return Path(env) if Path(env).is_file() else None
    for c in ("/usr/bin/chromium", shutil.which("chromium") or "", shutil.which("chromium-browser") or ""):
        if c and Path(c).is_file():
            return Path(c)
    return None


def screenshot_page(html: str | Path, png: str | Path, *, size: tuple[int, int] = (1400, 860),
                    state: str = "", actions: Sequence[str] = (), timeout_s: float = 120.0,
                    api: str = "__anatoface", panel: bool = True) -> list[str]:
    """Load a viewer page from disk in headless chromium and save a PNG of the whole window.

    Parameters
    ----------
    html : path
        Page written by :func:`anatoface.viewer.write_page`.
    png : path
        Output image.
    size : (width, height)
        Window size, CSS pixels.
    state : str
        Page settings as in the URL fragment, e.g. ``"side_by_side=1&opacity.scan=1&view=left"``
        (layer names as in ``__anatoface.layers()``, ``opacity.<scan|skin|skull>``,
        ``morph.<name>``, ``view=<front|left|right|three_quarter>``).
    actions : sequence of str
        JavaScript run after the page is ready, e.g. ``"__anatoface.toggle('scan', false)"``.
    timeout_s : float
        Longest wait for the page to become ready.
    api : str
        The page's scripting object: ``"__anatoface"`` (viewer) or ``"__anatoface_picker"``
        (landmark picker, :mod:`anatoface.viewer.picker`).
    panel : bool
        Show the viewer's side panel; ``False`` hides it (the ``panel=0`` setting of ``state``)
        and the 3-D view fills the whole ``size``.

    Returns
    -------
    list of str
        Console errors of the page (empty when all went well).

    Raises
    ------
    InputError
        Playwright or chromium is missing, or the page never became ready.
    """
    try:
        from playwright.sync_api import Error as PlaywrightError
        from playwright.sync_api import sync_playwright
    except ImportError:
        raise InputError("screenshots need the playwright package (pip install playwright)") from None
    chromium = find_chromium()
    if chromium is None:
        raise InputError("screenshots need chromium (apt-get install chromium, or set ANATOFACE_CHROMIUM)")
    if not panel:
        state = "&".join(s for s in (state.lstrip("#"), "panel=0") if s)
    html = Path(html)
    if not html.is_file():
        raise InputError(f"page not found: {html}")
    msgs: list[str] = []
    with sync_playwright() as p:
        try:
            b = p.chromium.launch(executable_path=str(chromium), args=list(CHROMIUM_ARGS))
        except PlaywrightError as e:
            raise InputError(f"chromium ({chromium}) did not start: {str(e).strip().splitlines()[0]}") from None
        try:
            page = b.new_page(viewport={"width": int(size[0]), "height": int(size[1])})
            page.on("console", lambda m: msgs.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda e: msgs.append(str(e)))
            try:  # the page carries the model's data inline: on a loaded machine it takes a while to parse
                page.goto(html.resolve().as_uri() + ("#" + state.lstrip("#") if state else ""),
                          timeout=timeout_s * 1000)
                page.wait_for_function(f"window.{api} && window.{api}.ready === true", timeout=timeout_s * 1000)
            except PlaywrightError:
                raise InputError(f"the page {html} did not finish loading within {timeout_s:g} s: "
                                 f"{'; '.join(msgs) or 'timeout'}") from None
            for a in actions:
                page.evaluate(a)
            with atomic_path(png) as tmp:  # written whole, then renamed
                page.screenshot(path=str(tmp))
            msgs.extend(page.evaluate(f"window.{api}.errors"))
        finally:
            b.close()
    return [m for m in msgs if not any(x in m for x in BENIGN_CONSOLE)]
