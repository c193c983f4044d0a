"""In the browser: a study launched from the Pipeline page ends in its results table; a robomimic
file and an MCAP log exported elsewhere import through the Demos page's file picker."""

from playwright.sync_api import expect

from server.exchange.files import export_file
from tests.e2e.browser import browser_page
from tests.exchange.test_files import example_demos
from tests.waits import HANG_S


def test_a_study_from_the_pipeline_page_shows_its_table(live_server):
    base, _ = live_server
    with browser_page() as page:
        page.goto(f"{base}/#/pipeline")
        form = page.locator('form.job[data-kind="study"]')
        form.locator("input[name=methods]").fill("mdc, gmr")
        form.locator("select[name=arm]").select_option("left")
        form.locator("input[name=folds]").fill("1")
        form.locator("input[name=rows]").fill("300")
        form.locator("button").click()
        page.wait_for_url("**/#/jobs/*")
        expect(page.locator("#job-detail .status")).to_have_text("succeeded", timeout=HANG_S * 1000)
        expect(page.locator("#job-detail h3", has_text="Results")).to_contain_text("2 of 2 configurations")
        table = page.locator(".study-table")
        expect(table).to_contain_text("left arm: 1 configurations per method (1 held-out folds × 1 seeds")
        expect(table).to_contain_text("gmr")
        expect(table).to_contain_text("g: significance group")  # the paired tests' letters


def test_robomimic_and_mcap_files_import_through_the_file_picker(live_server, tmp_path):
    base, _ = live_server
    hdf5, log = tmp_path / "lab.hdf5", tmp_path / "robot.mcap"
    hdf5.write_bytes(export_file("robomimic", example_demos(3)))
    log.write_bytes(export_file("mcap", example_demos(2, "right")))
    with browser_page() as page:
        page.goto(f"{base}/#/demos")
        expect(page.locator("#demos tbody tr[data-id]").first).to_be_visible()
        page.set_input_files("#files", [str(hdf5), str(log)])
        expect(page.locator("#toast")).to_contain_text("imported 5")
