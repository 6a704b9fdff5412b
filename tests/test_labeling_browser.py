"""The labeling page in headless Chromium (Debian's `chromium`, driven by Playwright, no browser
download): label pairs by clicking and by keyboard, undo, reload, close the tab, restart the server,
and find every answer kept. HASD_SCREENSHOT=path also writes a screenshot of the page there."""
from __future__ import annotations

import os

import pytest

from hasd_jax.labeling.screenshot import CHROMIUM, launch
from hasd_jax.labeling.server import make_app, start_in_thread
from test_labeling import make_run

if not os.path.exists(CHROMIUM) and not os.environ.get("CI"):
    pytest.skip(f"{CHROMIUM} missing (apt-get install chromium); CI=1 makes this a failure", allow_module_level=True)
try:
    from playwright.sync_api import expect, sync_playwright
except ImportError:
    if os.environ.get("CI"):
        raise
    pytest.skip("the playwright package is missing (pip install -e '.[test]')", allow_module_level=True)

N = 10


@pytest.fixture()
def session(tmp_path):
    """A served synthetic run and a browser page with console errors collected."""
    run = make_run(tmp_path, n=12)
    state = {"app": make_app(run, annotator="tester", queries=N, segment=10)}
    state["srv"], _ = start_in_thread(state["app"])
    with sync_playwright() as p:
        browser = launch(p)
        state["browser"] = browser
        yield state
        browser.close()
    state["srv"].shutdown()
    state["srv"].server_close()
    state["app"].store.close()


def open_page(browser, url, errors):
    page = browser.new_page(viewport={"width": 860, "height": 640})
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(url)
    return page


def at_query(page, qid: int, answered: int) -> None:
    expect(page.locator("body")).to_have_attribute("data-qid", str(qid))
    expect(page.locator("#progress")).to_have_text(f"{answered} / {N}")


def test_label_by_click_and_keyboard_then_reload(session):
    app, srv, browser = session["app"], session["srv"], session["browser"]
    errors: list[str] = []
    page = open_page(browser, srv.url, errors)
    at_query(page, 0, 0)
    expect(page.locator("#annotator")).to_have_value("tester")  # the server's --annotator
    for side in ("left", "right"):  # the rendered PNGs arrived (320 px square); no eval under our CSP
        expect(page.locator(f"#img-{side}")).to_have_js_property("naturalWidth", 320)

    page.click("#btn-left")
    at_query(page, 1, 1)
    page.keyboard.press("ArrowRight")
    at_query(page, 2, 2)
    page.click("#btn-equal")
    at_query(page, 3, 3)
    page.keyboard.press("s")  # skip
    at_query(page, 4, 4)
    page.keyboard.press("u")  # undo the skip
    at_query(page, 3, 3)
    expect(page.locator("#status")).to_contain_text("undone: skip")
    page.keyboard.press("2")  # right
    at_query(page, 4, 4)
    page.click("#btn-undo")
    at_query(page, 3, 3)
    page.keyboard.press("ArrowDown")  # equal
    at_query(page, 4, 4)
    expect(page.locator("#labels")).to_have_text("4")
    if os.environ.get("HASD_SCREENSHOT"):
        page.screenshot(path=os.environ["HASD_SCREENSHOT"], full_page=True)

    expected = [(0, "left"), (1, "right"), (2, "equal"), (3, "equal")]
    assert [(r["qid"], r["choice"]) for r in app.store.effective()] == expected

    page.reload()  # a reload resumes where the annotator stopped
    at_query(page, 4, 4)
    expect(page.locator("#labels")).to_have_text("4")
    page.close()  # a closed tab loses nothing

    srv.shutdown()  # nor does a server restart: a fresh app on the same folder resumes
    srv.server_close()
    app.store.close()
    app2 = make_app(app.run_dir, annotator="tester")
    srv2, _ = start_in_thread(app2)
    session.update(app=app2, srv=srv2)
    page = open_page(browser, srv2.url, errors)
    at_query(page, 4, 4)
    assert [(r["qid"], r["choice"]) for r in app2.store.effective()] == expected
    assert errors == []


def test_second_annotator_and_finishing(session):
    app, srv, browser = session["app"], session["srv"], session["browser"]
    errors: list[str] = []
    page = open_page(browser, srv.url + "?annotator=bob", errors)
    at_query(page, 0, 0)
    for i in range(N):
        page.keyboard.press("ArrowLeft" if i % 2 else "ArrowRight")
        expect(page.locator("#progress")).to_have_text(f"{i + 1} / {N}")
    expect(page.locator("#done")).to_be_visible()
    expect(page.locator("#btn-left")).to_be_disabled()
    page.keyboard.press("ArrowLeft")  # ignored once done
    assert app.store.count("bob") == N
    page.fill("#annotator", "carol")  # another person starts from the first query
    page.keyboard.press("Enter")
    page.locator("#annotator").blur()
    at_query(page, 0, 0)
    expect(page.locator("#labels")).to_have_text(str(N))  # the count of every annotator's labels
    page.fill("#annotator", "bad<name>")
    page.locator("#annotator").blur()
    expect(page.locator("#error")).to_be_visible()
    assert app.store.count() == N and errors == []
