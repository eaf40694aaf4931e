"""The WAM recording in a real browser: served on loopback, opened by headless Chromium, drawn.

Chromium (Debian's ``chromium``) is driven by Playwright for Python with software rendering
(SwiftShader); the machine's network may be closed, so the browser starts with every
background service off, a fresh profile, and every request that is not to the loopback
viewer is aborted. Outside CI the test skips when Chromium or Playwright is missing; in CI
(``CI=true``) it must run.
"""

from __future__ import annotations

import os
import shutil
import time
from pathlib import Path

import numpy as np
import pytest

from wam_mic.review import serve, write_recording

CHROMIUM = os.environ.get("WAM_MIC_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
IN_CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")
ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--enable-unsafe-swiftshader",
    "--use-angle=swiftshader",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-default-apps",
    "--disable-extensions",
]
VIEWPORT = {"width": 960, "height": 600}
LOAD_TIMEOUT = 120.0
"""Longest wait [s] from opening the page to a screenshot that shows the scene. One budget
for every step: on a quiet machine the scene shows within ~5 s, but while the viewer decodes
the recording its main thread draws no frame, and on two cores shared with the rest of the
suite a single screenshot has been seen to wait 20 s and more for one."""


def _playwright():
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        if IN_CI:
            raise
        pytest.skip("playwright is not installed (pip install playwright)")
    if not Path(CHROMIUM).is_file():
        if IN_CI:
            pytest.fail(f"no Chromium at {CHROMIUM} (bash .ci/chromium installs it)")
        pytest.skip(f"no Chromium at {CHROMIUM}")
    return sync_playwright


def scene_pixels(image: np.ndarray) -> dict[str, int]:
    """Pixels of the scene's own colours in an RGB image (H, W, 3), uint8.

    ``bag``: the bag's canvas (rgba 0.75 0.35 0.15: orange, hue 8-28 deg, saturation > 0.6);
    ``wam_silver``: the WAM's silver parts (0.65 0.67 0.70: a faintly blue grey);
    ``wam_black``: near-black neutral pixels, the WAM's black links (0.12 0.12 0.12) among
    them. The viewer's background, grid and panels have none of these colours.
    """
    rgb = image[..., :3].astype(int)
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    high, low = rgb.max(axis=-1), rgb.min(axis=-1)
    saturation = (high - low) / np.maximum(high, 1)
    hue = np.degrees(np.arctan2(np.sqrt(3.0) * (g - b), 2 * r - g - b)) % 360.0
    return {
        "bag": int(np.sum((hue >= 8) & (hue <= 28) & (saturation > 0.6) & (high > 90))),
        "wam_silver": int(
            np.sum((b > r + 4) & (b - r < 20) & (saturation < 0.15) & (high > 90) & (high < 200))
        ),
        "wam_black": int(np.sum((high <= 45) & (high - low <= 8))),
    }


MINIMUM = {"bag": 500, "wam_silver": 300, "wam_black": 1500}
"""What a drawn scene shows at least, in pixels of the 960 x 600 page (measured after 1 s of
the transport: ~2400, ~2600 and ~12500)."""


def _scene_region(image: np.ndarray) -> np.ndarray:
    # The blueprint gives the 3-D view the left 3/5 of the page, below the top bar and above
    # the (collapsed) time panel.
    height, width = image.shape[:2]
    return image[60 : height - 40, : int(0.58 * width)]


@pytest.fixture(scope="module")
def wam_recording(short_run, tmp_path_factory) -> Path:
    """1 s of the WAM transport, recorded (the same run as test_recording's)."""
    result = short_run("transport", duration=1.0)
    return write_recording(result, tmp_path_factory.mktemp("browser") / "transport.rrd")


def test_recording_shows_the_robot_in_chromium(wam_recording, tmp_path):
    sync_playwright = _playwright()
    from PIL import Image
    from playwright.sync_api import TimeoutError as PlaywrightTimeout

    screenshot = tmp_path / "viewer.png"
    counts = dict.fromkeys(MINIMUM, 0)
    waited = ""
    with serve(wam_recording, timeout=30.0) as viewer, sync_playwright() as playwright:
        context = playwright.chromium.launch_persistent_context(
            str(tmp_path / "profile"),
            executable_path=CHROMIUM,
            headless=True,
            args=ARGS,
            viewport=VIEWPORT,
            timeout=30_000,
        )
        try:
            page = context.pages[0] if context.pages else context.new_page()
            deadline = time.monotonic() + LOAD_TIMEOUT
            page.set_default_timeout(1000.0 * LOAD_TIMEOUT)
            # Nothing but the loopback viewer: fonts and telemetry hosts fail fast instead.
            page.route(
                "**/*",
                lambda route: (
                    route.continue_()
                    if route.request.url.startswith("http://127.0.0.1:")
                    else route.abort()
                ),
            )
            page.goto(viewer.web_url, wait_until="load")
            page.wait_for_selector("canvas", state="attached")
            while True:
                left = deadline - time.monotonic()
                try:
                    # A screenshot waits for the viewer's next frame: give it what is left.
                    page.screenshot(path=screenshot, timeout=1000.0 * max(left, 1.0))
                except PlaywrightTimeout:
                    waited = f"; no frame to screenshot by {LOAD_TIMEOUT} s"
                    break
                counts = scene_pixels(_scene_region(np.asarray(Image.open(screenshot))))
                if all(counts[k] >= n for k, n in MINIMUM.items()):
                    break
                if time.monotonic() > deadline or viewer.process.poll() is not None:
                    break
                time.sleep(0.5)
        finally:
            context.close()
    assert viewer.process.poll() is not None, "the server is stopped"
    assert all(counts[k] >= n for k, n in MINIMUM.items()), (
        f"the 3-D view does not show the scene within {LOAD_TIMEOUT} s: {counts} "
        f"(need {MINIMUM}){waited}; screenshot {screenshot}"
    )


def test_scene_pixels_ignore_an_empty_view():
    white = np.full((700, 740, 3), 250, dtype=np.uint8)
    grid = white.copy()
    grid[::40] = 215  # the 3-D view's grid lines
    assert scene_pixels(grid) == {"bag": 0, "wam_silver": 0, "wam_black": 0}
    bag = white.copy()
    bag[100:150, 100:200] = (191, 89, 38)
    assert scene_pixels(bag)["bag"] == 50 * 100
