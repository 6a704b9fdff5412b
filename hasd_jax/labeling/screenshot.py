"""Headless Chromium (Debian's `chromium`, driven by Playwright) for the docs screenshot and tests.

No browser download: Playwright is pointed at the system executable.
"""
from __future__ import annotations

import os
import shutil
import tempfile

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]


def launch(playwright, executable: str = CHROMIUM):
    return playwright.chromium.launch(executable_path=executable, args=CHROMIUM_ARGS, headless=True)


def screenshot(run_dir: str, out: str, label_dir: str | None = None, chromium: str = CHROMIUM,
               answers: int = 3) -> None:
    """Serve the run (into a scratch labeling folder unless given), answer a few pairs, shoot."""
    from playwright.sync_api import expect, sync_playwright

    from hasd_jax.labeling.server import make_app, start_in_thread

    scratch = None if label_dir else tempfile.mkdtemp(prefix="hasd-labeling-")
    app = make_app(run_dir, label_dir or scratch, annotator="alice", queries=50)
    srv, _ = start_in_thread(app)
    try:
        with sync_playwright() as p:
            browser = launch(p, chromium)
            page = browser.new_page(viewport={"width": 860, "height": 640})
            page.goto(srv.url)
            page.wait_for_selector("body[data-qid='0']")
            for i in range(answers):
                page.keyboard.press("ArrowLeft" if i % 2 else "ArrowRight")
                page.wait_for_selector(f"body[data-qid='{i + 1}']")
            for side in ("left", "right"):  # images loaded (the page's CSP forbids eval-based waits)
                expect(page.locator(f"#img-{side}")).to_have_js_property("naturalWidth", 320)
            os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
            page.screenshot(path=out, full_page=True)
            browser.close()
    finally:
        srv.shutdown()
        srv.server_close()
        app.store.close()
        if scratch:
            shutil.rmtree(scratch, ignore_errors=True)
