"""Review flows that change data, in a real browser (issue: labelling and review a researcher can trust)."""

import re
from pathlib import Path

from playwright.sync_api import expect

from server.exchange.files import read_demo_file
from tests.e2e.browser import browser_page
from tests.waits import http

TAGS = 8  # the tags column of the demo table (after "recorded by")


def test_bulk_tagging_across_pages_adds_and_removes_tags(live_server):
    base, _ = live_server
    http.patch(f"{base}/api/demos/3", json={"tags": ["good", "smooth"]}).raise_for_status()
    with browser_page() as page:
        page.on("dialog", lambda dialog: dialog.accept())
        page.goto(f"{base}/#/demos")
        page.locator('#demos tr[data-id="3"] .pick').check()
        page.click("#next")
        page.locator('#demos tr[data-id="30"] .pick').check()
        expect(page.locator("#bulk-count")).to_have_text("2 selected on 2 pages")
        page.fill("#bulk-tag", "recheck")
        page.click("#bulk-tag-go")
        expect(page.locator('#demos tr[data-id="30"] td').nth(TAGS)).to_have_text("recheck")
        assert http.get(f"{base}/api/demos/3").json()["tags"] == ["good", "smooth", "recheck"]

        page.locator('#demos tr[data-id="30"] .pick').check()
        page.click("#prev")
        page.locator('#demos tr[data-id="3"] .pick').check()
        page.fill("#bulk-tag", "smooth")
        page.click("#bulk-untag-go")
        expect(page.locator('#demos tr[data-id="3"] td').nth(TAGS)).to_have_text("good, recheck")
    assert http.get(f"{base}/api/demos/30").json()["tags"] == ["recheck"]  # it had no "smooth" to lose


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
        # The handler answers "stay"; expect_event waits until the page has asked (an action
        # whose dialog nobody answers would stall).
        page.once("dialog", lambda dialog: dialog.dismiss())
        with page.expect_event("dialog") as leaving:
            page.click('#nav a[data-page="jobs"]')
        assert "unsaved label edits" in leaving.value.message
        expect(page.locator("#labels textarea[name=notes]")).to_have_value("half-typed note")  # kept
        page.once("dialog", lambda dialog: dialog.dismiss())
        with page.expect_event("dialog") as switching:
            page.locator("#demos tbody tr[data-id]").nth(1).click()
        assert "unsaved label edits" in switching.value.message
        expect(page.locator("#detail h2")).to_contain_text(f"Demo {first_right} ")  # stayed on the edited one


def test_find_odd_demos_puts_the_odd_one_first_with_its_reason(live_server):
    base, _ = live_server
    samples = http.get(f"{base}/api/demos/1").json()["samples"]
    slow = [q for q in samples for _ in range(4)]  # the same path at a quarter of the speed
    odd = http.post(f"{base}/api/demos", json={"arm": "left", "rate_hz": 50, "samples": slow}).json()
    with browser_page() as page:
        page.goto(f"{base}/#/demos")
        page.click("#suspicions")
        expect(page.locator("#f-sort")).to_have_value("-suspicion")
        first = page.locator("#demos tbody tr[data-id]").first
        expect(first).to_have_attribute("data-id", str(odd["id"]))
        expect(first.locator(".badge.warn")).to_have_attribute("title", re.compile("it lasts"))
        expect(page.locator("#detail h2")).to_contain_text(f"Demo {odd['id']} ")  # review starts there


def test_all_demos_of_a_grasp_on_one_plot_and_one_click_away(live_server):
    base, _ = live_server
    with browser_page() as page:
        page.goto(f"{base}/#/targets")
        page.locator("button.grasp-demos").first.click()
        plot = page.locator(".grasp-panel .grasp-plot svg").first
        expect(plot.locator("polyline")).to_have_count(5)  # 4 demos and their template
        expect(page.locator(".grasp-panel .hint").first).to_contain_text("4 demos")
        plot.locator("polyline").first.dispatch_event("click")  # a curve is a thin stroke: its handler is what counts
        page.wait_for_url("**/#/demos?demo=*")
        expect(page.locator("#detail h2")).to_contain_text("Demo ")


def test_a_demo_is_trimmed_on_its_page_and_the_trim_can_be_removed(live_server):
    base, _ = live_server
    with browser_page() as page:
        page.goto(f"{base}/#/demos?demo=2")
        expect(page.locator("#detail h2")).to_contain_text("Demo 2 ")
        page.fill("#labels input[name=trim_start]", "0.3")
        page.fill("#labels input[name=trim_end]", "1.5")
        page.click("#labels button[type=submit]")
        expect(page.locator("#save-msg")).to_have_text("saved")
        expect(page.locator("#joints-plot rect.band")).to_have_count(2)  # what the trim leaves out, shaded
        demo = http.get(f"{base}/api/demos/2").json()
        assert (demo["trim_start_s"], demo["trim_end_s"]) == (0.3, 1.5)

        page.fill("#labels input[name=trim_end]", "")  # one bound alone: refused, the trim kept
        page.click("#labels button[type=submit]")
        expect(page.locator("#save-msg")).to_contain_text("give both the start and the end")
        assert http.get(f"{base}/api/demos/2").json()["trim_end_s"] == 1.5
        page.fill("#labels input[name=trim_end]", "1.5")

        from tests.e2e.test_segments import drag_span

        drag_span(page, "approach", 0.02, 0.5)  # starting in the shaded, trimmed-off part
        expect(page.locator("#seg-list")).to_contain_text("approach")
        page.click("#trim-reset")
        page.click("#labels button[type=submit]")
        expect(page.locator("#save-msg")).to_have_text("saved")
        expect(page.locator("#joints-plot rect.band")).to_have_count(0)
    assert http.get(f"{base}/api/demos/2").json()["trim_start_s"] is None


def test_at_800_px_the_pages_fit_and_the_import_is_reachable_by_keyboard(live_server):
    base, _ = live_server
    with browser_page(width=800, height=700) as page:
        for route in ("demos", "jobs", "targets", "models"):
            page.goto(f"{base}/#/{route}")
            expect(page.locator("#nav a.active")).to_have_attribute("data-page", route)
            expect(page.locator("#page section").first).to_be_visible()
            page.wait_for_load_state("networkidle")  # the lists are filled in
            assert page.evaluate("document.documentElement.scrollWidth") <= 800, route
        page.goto(f"{base}/#/demos")
        expect(page.locator("#demos tbody tr[data-id]").first).to_be_visible()
        page.evaluate("document.querySelector('#files').addEventListener('click', () => (window.opened = true))")
        page.locator("#choose").focus()
        page.keyboard.press("Enter")  # a button: Tab reaches it, Enter opens the file picker
        page.wait_for_function("window.opened === true")


def export_ticked(base: str, demo_ids: tuple[int, ...], format: str) -> tuple[str, bytes]:
    """Tick demos on the Demos page, export them in ``format``: the download's name and bytes."""
    with browser_page() as page:
        page.goto(f"{base}/#/demos")
        for demo_id in demo_ids:
            page.locator(f'#demos tr[data-id="{demo_id}"] .pick').check()
        page.select_option("#export-format", format)
        with page.expect_download() as download:
            page.click("#export")
        return download.value.suggested_filename, Path(download.value.path()).read_bytes()


def test_export_the_ticked_demos_as_a_lerobot_dataset_and_an_mcap_log(live_server):
    import io
    import json
    import zipfile

    base, _ = live_server
    name, data = export_ticked(base, (1, 2), "lerobot")
    info = json.loads(zipfile.ZipFile(io.BytesIO(data)).read("meta/info.json"))
    assert name == "teachbench-lerobot.zip" and info["total_episodes"] == 2 and info["robot_type"] == "pepper"
    name, log = export_ticked(base, (1, 2), "mcap")  # for Foxglove
    assert name == "teachbench-mcap.mcap"
    assert [labels["demo_id"] for _, labels in read_demo_file("log.mcap", log)] == [1, 2]


def test_shortcuts_fire_only_as_plain_keys_outside_controls_and_can_be_undone(live_server):
    base, _ = live_server
    with browser_page() as page:
        writes = []
        page.on("request", lambda r: r.method == "PATCH" and writes.append(r.url))
        page.goto(f"{base}/#/demos")
        page.locator('#demos tr[data-id="20"]').click()
        expect(page.locator("#detail h2")).to_contain_text("Demo 20 ")
        page.keyboard.press("Control+a")
        page.keyboard.press("Meta+r")
        page.focus("#show3d")
        page.keyboard.press("a")  # meant for the button, not a label
        page.locator('#demos tr[data-id="20"]').focus()
        page.keyboard.press("j")  # a plain key on the list: its request is issued after any earlier one
        expect(page.locator("#detail h2")).to_contain_text("Demo 21 ")
        assert writes == [] and http.get(f"{base}/api/demos/20").json()["status"] == "new"

        page.keyboard.press("a")
        expect(page.locator("#toast")).to_contain_text("demo 21 accepted")
        assert http.get(f"{base}/api/demos/21").json()["status"] == "accepted"
        page.click("#toast button")  # Undo
        expect(page.locator("#toast")).to_contain_text("demo 21 back to new")
        assert http.get(f"{base}/api/demos/21").json()["status"] == "new"
        page.click("details.history summary")
        expect(page.locator("#history li").first).to_contain_text("local · status: accepted → new")
        expect(page.locator("#history li").nth(1)).to_contain_text("local · status: new → accepted")


def test_reviewing_a_filtered_list_shows_every_demo_in_turn(live_server):
    base, _ = live_server
    queue = [d["id"] for d in http.get(f"{base}/api/demos", params={"arm": "right", "status": "new"}).json()["data"]]
    with browser_page() as page:
        page.goto(f"{base}/#/demos?arm=right&status=new")
        expect(page.locator("#detail h2")).to_contain_text(f"Demo {queue[0]} ")
        for reviewed, following in zip(queue[:4], queue[1:5], strict=True):
            page.keyboard.press("a")
            expect(page.locator("#detail h2")).to_contain_text(f"Demo {following} ")  # not one further
            assert http.get(f"{base}/api/demos/{reviewed}").json()["status"] == "accepted"
    assert http.get(f"{base}/api/demos/{queue[4]}").json()["status"] == "new"


def test_observations_and_targets_are_deleted_from_the_page_saying_what_depends_on_them(live_server):
    base, _ = live_server
    target = http.get(f"{base}/api/targets").json()["data"][0]
    with browser_page() as page:
        page.goto(f"{base}/#/targets")
        article = page.locator("article.target", has=page.locator(f'button.delete-target[data-id="{target["id"]}"]'))
        expect(article.locator("figure.obs")).to_have_count(5)
        page.once("dialog", lambda dialog: dialog.accept())
        with page.expect_event("dialog") as asked:
            article.locator("button.delete-obs").first.click()
        expect(article.locator("figure.obs")).to_have_count(4)
        page.once("dialog", lambda dialog: dialog.dismiss())
        with page.expect_event("dialog") as asked:
            article.locator("button.delete-target").click()
        assert "4 demos end at this grasp" in asked.value.message  # said before anything goes
    assert len(http.get(f"{base}/api/targets/{target['id']}").json()["observations"]) == 4  # kept: dismissed


def test_bulk_tags_typed_with_commas_are_several_tags(live_server):
    base, _ = live_server
    with browser_page() as page:
        page.on("dialog", lambda dialog: dialog.accept())
        page.goto(f"{base}/#/demos")
        page.locator('#demos tr[data-id="4"] .pick').check()
        page.fill("#bulk-tag", "wobbly, retake")
        page.click("#bulk-tag-go")
        expect(page.locator('#demos tr[data-id="4"] td').nth(TAGS)).to_have_text("wobbly, retake")
    assert http.get(f"{base}/api/demos/4").json()["tags"] == ["wobbly", "retake"]


def test_ticked_demos_are_deleted_in_one_request(live_server):
    base, _ = live_server
    with browser_page() as page:
        page.on("dialog", lambda dialog: dialog.accept())  # "Delete 2 demos …?"
        deletes = []
        page.on("request", lambda r: r.url.endswith("/api/demos/bulk-delete") and deletes.append(r.post_data_json))
        page.goto(f"{base}/#/demos")
        page.locator('#demos tr[data-id="7"] .pick').check()
        page.locator('#demos tr[data-id="8"] .pick').check()
        page.click("#bulk-delete")
        expect(page.locator("#toast")).to_contain_text("2 demos deleted")
        expect(page.locator('#demos tr[data-id="7"]')).to_have_count(0)
    assert deletes == [{"ids": [7, 8]}]
    assert [http.get(f"{base}/api/demos/{i}").status_code for i in (7, 8)] == [404, 404]


def test_a_page_left_behind_stops_listening(live_server):
    """The review keys belong to the Demos page: once the user is on another page, "a" and "r"
    change no label (the router ends what a page started when it is left)."""
    base, _ = live_server
    with browser_page() as page:
        page.goto(f"{base}/#/demos?demo=2")
        expect(page.locator("#detail h2")).to_contain_text("Demo 2 ")
        page.click('#nav a[data-page="jobs"]')
        expect(page.locator("#jobs")).to_be_visible()
        page.locator("header h1").click()  # the focus off the nav link: keys go to the page
        page.keyboard.press("r")
        page.keyboard.press("a")
        page.go_back()  # to demo 2 again, where the keys act
        expect(page.locator("#detail h2")).to_contain_text("Demo 2 ")
        assert http.get(f"{base}/api/demos/2/history").json()["count"] == 0  # nothing changed meanwhile
        page.locator("header h1").click()
        page.keyboard.press("r")
        expect(page.locator('#demos tr[data-id="2"] .status')).to_have_text("rejected")
    assert http.get(f"{base}/api/demos/2/history").json()["count"] == 1


def test_the_robot_is_calibrated_from_the_targets_page(live_server):
    base, _ = live_server
    with browser_page() as page:
        page.goto(f"{base}/#/targets")
        expect(page.locator("#calibration-result")).to_contain_text("Not calibrated yet")
        page.click("#calibrate")
        expect(page.locator("#calibration-result")).to_contain_text("Calibration 1")
        expect(page.locator("#calibrate-status")).to_contain_text("succeeded")
        expect(page.locator("table.calibration-residuals tr")).to_have_count(3)  # header, left, right
        expect(page.locator("svg.residual-map circle")).to_have_count(3 * 24)
        expect(page.locator("table.calibration-parameters tr")).to_have_count(1 + 18)
    calibration = http.get(f"{base}/api/calibrations/1").json()
    assert calibration["in_use"] and len(calibration["target_ids"]) == 24
