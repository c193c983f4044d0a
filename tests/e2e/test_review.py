"""Review flows that change data, in a real browser (issue: labelling and review a researcher can trust)."""

import httpx
from playwright.sync_api import expect

from tests.e2e.browser import browser_page


def test_bulk_tagging_across_pages_adds_and_removes_tags(live_server):
    base, _ = live_server
    httpx.patch(f"{base}/api/demos/3", json={"tags": ["good", "smooth"]}).raise_for_status()
    with browser_page() as page:
        page.on("dialog", lambda dialog: dialog.accept())
        page.goto(f"{base}/#/demos")
        page.locator('#demos tr[data-id="3"] .pick').check()
        page.click("#next")
        page.locator('#demos tr[data-id="30"] .pick').check()
        expect(page.locator("#bulk-count")).to_have_text("2 selected on 2 pages")
        page.fill("#bulk-tag", "recheck")
        page.click("#bulk-tag-go")
        expect(page.locator('#demos tr[data-id="30"] td').last).to_have_text("recheck")
        assert httpx.get(f"{base}/api/demos/3").json()["tags"] == ["good", "smooth", "recheck"]

        page.locator('#demos tr[data-id="30"] .pick').check()
        page.click("#prev")
        page.locator('#demos tr[data-id="3"] .pick').check()
        page.fill("#bulk-tag", "smooth")
        page.click("#bulk-untag-go")
        expect(page.locator('#demos tr[data-id="3"] td').last).to_have_text("good, recheck")
    assert httpx.get(f"{base}/api/demos/30").json()["tags"] == ["recheck"]  # it had no "smooth" to lose
