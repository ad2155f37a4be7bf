"""Headless Chromium through Playwright, for the browser tests and bench/app.py: the Debian `chromium` (no
browser download), every request outside 127.0.0.1 sent to a dead proxy, and what the page did recorded."""
from __future__ import annotations

import shutil
from contextlib import contextmanager

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
ARGS = ["--no-sandbox", "--disable-background-networking", "--disable-component-update", "--disable-sync",
        "--no-first-run", "--disable-extensions", "--proxy-server=127.0.0.1:9",
        "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]


def playwright_missing() -> str | None:
    """Why the browser tests cannot run here, or None."""
    if CHROMIUM is None:
        return "Chromium is not installed (./run installs it)"
    try:
        import playwright.sync_api  # noqa: F401  (only: is it installed)
    except ImportError:
        return "playwright is not installed (pip install -e '.[test]')"
    return None


class Recorder:
    """The requests a page made and the errors it reported (page errors, console errors, failed loads)."""

    def __init__(self, page):
        self.requests, self.errors = [], []
        page.on("request", lambda r: self.requests.append(r.url))
        page.on("pageerror", lambda e: self.errors.append(f"page error: {e}"))
        page.on("console", lambda m: self.errors.append(f"console: {m.text}") if m.type == "error" else None)
        page.on("requestfailed", lambda r: self.errors.append(f"load failed: {r.url} {r.failure}"))


@contextmanager
def chromium(width: int = 1200, height: int = 1600):
    """(browser, page, recorder) on a fresh headless Chromium with a width × height px viewport."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS, headless=True)
        try:
            page = browser.new_page(viewport={"width": width, "height": height}, device_scale_factor=1)
            yield browser, page, Recorder(page)
        finally:
            browser.close()
