"""Headless Chromium over its DevTools protocol (playwright, pointed at the system browser).

playwright cannot download its own browsers here, so `launch` uses Debian's `chromium` (or
$MORPHIK_CHROMIUM). WebGL runs on SwiftShader (software), which needs `--enable-unsafe-swiftshader`.
"""
from __future__ import annotations

import contextlib
import os
import shutil
import time
from typing import Iterator, Optional

from ..errors import BrowserNotFound

CHROMIUM_ENV = "MORPHIK_CHROMIUM"
CANDIDATES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable", "chrome")
CHROMIUM_ARGS = ["--enable-unsafe-swiftshader", "--use-angle=swiftshader", "--ignore-gpu-blocklist",
                 "--enable-webgl", "--no-sandbox", "--disable-dev-shm-usage", "--hide-scrollbars",
                 "--force-device-scale-factor=1", "--font-render-hinting=none"]
HIDE_NOTICES = ".mantine-Notifications-root, .mantine-Notification-root { display: none !important; }"
"""viser's "software WebGL" notification would cover part of the picture."""


def find_chromium() -> str:
    """The Chromium executable: $MORPHIK_CHROMIUM, else the first of `CANDIDATES` on PATH."""
    env = os.environ.get(CHROMIUM_ENV)
    if env:
        if os.path.isfile(env) and os.access(env, os.X_OK):
            return env
        raise BrowserNotFound(f"${CHROMIUM_ENV}={env} is not an executable file")
    for name in CANDIDATES:
        path = shutil.which(name)
        if path:
            return path
    raise BrowserNotFound("no Chromium found for --screenshot: install the Debian package `chromium` "
                          f"(apt-get install -y chromium) or set ${CHROMIUM_ENV}")


def _playwright():
    try:
        from playwright.sync_api import sync_playwright
    except ImportError as e:
        raise BrowserNotFound("--screenshot needs the Python package `playwright` "
                              "(pip install \"morphik[viewer]\")") from e
    return sync_playwright


@contextlib.contextmanager
def page(width: int = 1280, height: int = 800, executable: Optional[str] = None) -> Iterator:
    """A playwright page in headless Chromium with software WebGL; closed on exit."""
    exe = executable or find_chromium()
    sync_playwright = _playwright()
    with sync_playwright() as p:
        try:
            browser = p.chromium.launch(executable_path=exe, headless=True, args=CHROMIUM_ARGS)
        except Exception as e:  # noqa: BLE001  (playwright's launch errors are plain Exceptions)
            first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
            raise BrowserNotFound(f"cannot start {exe} headless: {first}") from e
        try:
            pg = browser.new_page(viewport={"width": width, "height": height}, device_scale_factor=1)
            yield pg
        finally:
            browser.close()


def open_viewer(pg, url: str, update: int, timeout: float = 60.0) -> None:
    """Load the viewer at `url` and wait until it shows update `update` (the scene-ready signal)."""
    pg.goto(url, wait_until="load", timeout=timeout * 1e3)
    pg.add_style_tag(content=HIDE_NOTICES)
    wait_ready(pg, update, timeout)


def wait_ready(pg, update: int, timeout: float = 60.0) -> None:
    """Wait until the page's ready marker reaches `update`, then until two rendered frames have passed."""
    pg.wait_for_function(
        "n => { const e = document.getElementById('morphik-ready');"
        " return e !== null && parseInt(e.dataset.update || '0') >= n; }",
        arg=int(update), timeout=timeout * 1e3, polling=100)
    pg.evaluate("() => new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")


def capture_stable(pg, path: Optional[str] = None, timeout: float = 30.0, interval: float = 0.4) -> bytes:
    """A PNG of the page once two consecutive captures are identical (meshes uploaded, transitions done)."""
    end = time.monotonic() + timeout
    prev = pg.screenshot(type="png")
    while True:
        time.sleep(interval)
        cur = pg.screenshot(type="png")
        if cur == prev or time.monotonic() > end:
            break
        prev = cur
    if path:
        with open(path, "wb") as fh:
            fh.write(cur)
    return cur
