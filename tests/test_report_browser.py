"""The report in a real browser: headless Chromium (Debian's ``chromium``) through playwright.

Checks that the page loads offline without console errors, that the 3D views render on a
non-blank WebGL canvas, and that a screenshot of a view is not one flat colour. Skipped when
Chromium or playwright is not installed (Debian: ``apt-get install -y chromium``).
"""

from __future__ import annotations

import pathlib

import numpy as np
import pytest
from PIL import Image
from test_report import analyzed_output, copy_output

from grasptrace.report import write_report

CHROMIUM = pathlib.Path("/usr/bin/chromium")
ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    # WebGL without a GPU: the SwiftShader software renderer.
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
]

# Console messages Chromium itself prints about software WebGL: not the page's errors.
BENIGN = (
    "GPU stall due to ReadPixels",
    "willReadFrequently",
    "Automatic fallback to software WebGL",
)


@pytest.fixture(scope="module")
def browser_page(tmp_path_factory):
    if not CHROMIUM.is_file():
        pytest.skip(f"{CHROMIUM} not installed (apt-get install -y chromium)")
    sync_api = pytest.importorskip("playwright.sync_api")
    out = copy_output(analyzed_output(tmp_path_factory), tmp_path_factory.mktemp("b") / "out")
    report = write_report(out, quiet=True)
    user_data = tmp_path_factory.mktemp("chromium-profile")
    messages: list[tuple[str, str]] = []
    with sync_api.sync_playwright() as pw:
        ctx = pw.chromium.launch_persistent_context(
            str(user_data),
            executable_path=str(CHROMIUM),
            args=ARGS,
            headless=True,
            viewport={"width": 1280, "height": 900},
            offline=True,
        )
        try:
            page = ctx.new_page()
            page.on("console", lambda m: messages.append((m.type, m.text)))
            page.on("pageerror", lambda e: messages.append(("pageerror", str(e))))
            page.goto(report.as_uri(), wait_until="load")
            page.wait_for_function(
                "() => document.querySelectorAll('.plotly-graph-div .main-svg').length > 0"
                " && window.Plotly !== undefined",
                timeout=60_000,
            )
            page.wait_for_timeout(1500)  # let WebGL finish drawing
            yield page, messages, out
        finally:
            ctx.close()


def test_no_console_errors(browser_page):
    _, messages, _ = browser_page
    errors = [
        (kind, text)
        for kind, text in messages
        if kind in ("error", "pageerror") and not any(b in text for b in BENIGN)
    ]
    assert errors == []


def test_3d_views_render_on_webgl(browser_page):
    page, _, _ = browser_page
    assert page.evaluate("() => !!document.createElement('canvas').getContext('webgl')")
    # Every interactive view holds a sized WebGL canvas (plotly's gl3d scenes).
    for view in ("#view-grasp-0", "#view-object-0"):
        info = page.evaluate(
            """(sel) => Array.from(document.querySelectorAll(sel + ' canvas')).map(c => {
                const gl = c.getContext('webgl') || c.getContext('webgl2');
                return {w: c.width, h: c.height, gl: !!gl};
            })""",
            view,
        )
        assert any(c["gl"] and c["w"] > 100 and c["h"] > 100 for c in info), (view, info)
    # The robot's gripper is drawn on the object (its legend entry is on the page).
    legend = page.evaluate(
        "() => Array.from(document.querySelectorAll('#view-object-0 .legendtext'))"
        ".map(e => e.textContent)"
    )
    assert "parallel_jaw gripper" in legend and "parallel_jaw path" in legend, legend


def test_screenshot_is_not_blank(browser_page, tmp_path):
    page, _, _ = browser_page
    view = page.locator("#view-grasp-0")
    view.scroll_into_view_if_needed()
    page.wait_for_timeout(800)
    shot = tmp_path / "grasp-view.png"
    view.screenshot(path=str(shot))
    rgb = np.asarray(Image.open(shot).convert("RGB")).reshape(-1, 3)
    colours = np.unique(rgb, axis=0)
    # Shaded surfaces: thousands of colours (~5800 seen); the view's SVG layers alone (the
    # WebGL canvases hidden) give ~200.
    assert len(colours) > 1000
    # The re-oriented hand is drawn in skin colour: ~10,000 reddish-beige pixels seen (the
    # legend's swatch alone, canvases hidden: ~150).
    r, g, b = rgb.astype(int).T
    assert np.count_nonzero((r > 150) & (r - b > 40) & (g > 100)) > 2000
    full = tmp_path / "report.png"
    page.screenshot(path=str(full), full_page=True)
    assert Image.open(full).size[1] > 2000
