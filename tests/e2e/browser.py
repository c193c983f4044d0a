"""Headless Debian chromium driven by Playwright, as CI runs it."""

from __future__ import annotations

from contextlib import contextmanager

from playwright.sync_api import sync_playwright

from tests.waits import PAGE_S

CHROMIUM = "/usr/bin/chromium"
FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
WEBGL_FLAGS = ["--use-gl=swiftshader", "--enable-unsafe-swiftshader"]


@contextmanager
def browser_page(webgl: bool = False, width: int = 1280, height: int = 800):
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=FLAGS + (WEBGL_FLAGS if webgl else []))
        try:
            page = browser.new_page(viewport={"width": width, "height": height})
            page.set_default_timeout(PAGE_S * 1000)  # actions (click, fill) wait as long as expectations
            yield page
        finally:
            browser.close()
