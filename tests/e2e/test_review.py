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


def test_the_address_keeps_filters_page_and_demo_and_unsaved_edits_are_not_dropped(live_server):
    base, _ = live_server
    with browser_page() as page:
        page.goto(f"{base}/#/demos")
        page.select_option("#f-arm", "right")
        page.click("#next")
        expect(page.locator("#range")).to_contain_text("26–")
        first_right = page.locator("#demos tbody tr[data-id]").first.get_attribute("data-id")
        expect(page.locator("#detail h2")).to_contain_text(f"Demo {first_right} ")  # a demo of the list
        page.goto(f"{base}/#/models")
        page.go_back()
        expect(page.locator("#f-arm")).to_have_value("right")
        expect(page.locator("#range")).to_contain_text("26–")
        expect(page.locator("#detail h2")).to_contain_text(f"Demo {first_right} ")
        assert "arm=right" in page.url and "offset=25" in page.url

        page.fill("#labels textarea[name=notes]", "half-typed note")
        dialogs = []
        page.once("dialog", lambda dialog: (dialogs.append(dialog.message), dialog.dismiss()))
        page.click('#nav a[data-page="jobs"]')
        expect(page.locator("#labels textarea[name=notes]")).to_have_value("half-typed note")  # kept
        assert dialogs and "unsaved label edits" in dialogs[0]
        page.once("dialog", lambda dialog: dialog.dismiss())
        other = page.locator("#demos tbody tr[data-id]").nth(1)
        other.click()
        expect(page.locator("#detail h2")).to_contain_text(f"Demo {first_right} ")  # stayed on the edited one
