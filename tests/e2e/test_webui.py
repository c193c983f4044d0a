"""A new user's session in a real browser: label, bulk-reject, train, read the report, show in 3D."""

import re
import time

from playwright.sync_api import expect
from sqlalchemy import create_engine
from sqlalchemy.orm import Session

from storage.models import Model
from tests.e2e.browser import browser_page
from tests.waits import HANG_S, http


def copy_of_model(data_dir, model_id: int) -> int:
    """Another row for a stored model (its files shared), straight into the live server's database."""
    engine = create_engine(f"sqlite:///{data_dir / 'teachbench.db'}")
    with Session(engine) as session:
        model = session.get(Model, model_id)
        columns = ("kind", "arm", "params", "metrics", "artifact", "sha256", "report", "job_id")
        twin = Model(**{c: getattr(model, c) for c in columns})
        session.add(twin)
        session.commit()
        twin_id = twin.id
    engine.dispose()
    return twin_id


def test_a_researchers_first_session(live_server, tmp_path):
    base, viser_port = live_server
    with browser_page(webgl=True) as page:
        page.on("dialog", lambda dialog: dialog.accept())  # confirm bulk actions
        page.goto(f"{base}/#/demos")
        expect(page.locator("#demos tbody tr[data-id]").first).to_be_visible()
        page.screenshot(path=tmp_path / "demos.png")

        # Label demo 3 and reload: the label is kept.
        page.locator('#demos tr[data-id="3"]').click()
        expect(page.locator("#detail h2")).to_contain_text("Demo 3")
        page.select_option("#labels select[name=status]", "accepted")
        page.fill("#labels input[name=tags]", "smooth, first-pass")
        page.fill("#labels textarea[name=notes]", "clean approach")
        page.click("#labels button[type=submit]")
        expect(page.locator("#save-msg")).to_have_text("saved")
        page.reload()
        page.locator('#demos tr[data-id="3"]').click()
        expect(page.locator("#labels select[name=status]")).to_have_value("accepted")
        expect(page.locator("#labels textarea[name=notes]")).to_have_value("clean approach")

        # Bulk-reject two demos.
        page.locator('#demos tr[data-id="5"] .pick').check()
        page.locator('#demos tr[data-id="6"] .pick').check()
        page.click("#bulk-reject")
        expect(page.locator('#demos tr[data-id="5"] .status')).to_have_text("rejected")
        expect(page.locator('#demos tr[data-id="6"] .status')).to_have_text("rejected")

        # Keyboard review: j moves on, r rejects the current one.
        page.locator('#demos tr[data-id="1"]').click()
        expect(page.locator("#detail h2")).to_contain_text("Demo 1 ")
        page.keyboard.press("j")
        expect(page.locator("#detail h2")).to_contain_text("Demo 2")

        # Launch a short pipeline and watch it finish.
        page.goto(f"{base}/#/pipeline")
        form = page.locator('form.job[data-kind="pipeline"]')
        form.locator("input[name=rows]").fill("600")
        form.locator("input[name=epochs]").fill("2")
        form.locator("input[name=off_grid]").fill("1")
        form.locator("select[name=input_mode]").select_option("bench")
        form.locator("button").click()
        page.wait_for_url("**/#/jobs/*")
        expect(page.locator("#job-detail .status")).to_have_text("succeeded", timeout=HANG_S * 1000)
        expect(page.locator("#loss svg polyline").first).to_be_visible()
        page.screenshot(path=tmp_path / "jobs.png")

        # Open the first model's report and see its figures rendered.
        page.locator("#job-detail a", has_text="model").first.click()
        figure = page.locator("img.figure").first
        expect(figure).to_be_visible()
        page.wait_for_function(
            "() => [...document.querySelectorAll('img.figure')].every(i => i.complete && i.naturalWidth > 100)"
        )
        assert page.locator("img.figure").count() >= 6
        expect(page.locator(".card h4").first).to_have_text("Trained on")
        expect(page.locator(".card", has_text="Held-out grasps")).to_contain_text(" mm")
        expect(page.locator(".teach-next li").first).to_contain_text("mm error")
        page.screenshot(path=tmp_path / "models.png", full_page=True)

        # Accept this model with a note: the list marks it as the one predict serves.
        page.fill(".decide .note", "first try")
        page.click(".decide .accept")
        expect(page.locator(".decide .verdict")).to_contain_text("accepted")
        expect(page.locator("#models tbody")).to_contain_text("✓ accepted · serving")
        # Every page's header says what predict serves, since when and why.
        accepted = int(page.url.rsplit("/", 1)[1])
        serving = page.locator(f'#serving a[href="#/models/{accepted}"]')
        expect(serving).to_have_attribute("title", re.compile(r"since .*: accepted by local: first try"))

        # Compare: never across arms; within one, every figure says what it is and over how many.
        arms = {m["id"]: m["arm"] for m in http.get(f"{base}/api/models").json()["data"]}
        other_arm = next(i for i, arm in arms.items() if arm not in (arms[accepted], None))
        page.locator(f'#models tr[data-id="{accepted}"] .pick').check()
        page.locator(f'#models tr[data-id="{other_arm}"] .pick').check()
        page.click("#compare")
        expect(page.locator("#toast")).to_contain_text("compare models of one arm at a time")
        twin = copy_of_model(tmp_path, accepted)  # a second model of the same arm, from the same files
        page.reload()
        page.locator(f'#models tr[data-id="{accepted}"] .pick').check()
        page.locator(f'#models tr[data-id="{twin}"] .pick').check()
        page.click("#compare")
        held_out = page.locator(".compare-table tr", has_text="held-out median mm").locator("td").first
        expect(held_out).to_have_attribute(
            "title", re.compile(r"\d+ trajectories from \d+ held-out grasps \(fold \d+\)")
        )
        violations = page.locator(".compare-table tr", has_text="limit violations").locator("td").first
        expect(violations).to_have_text(re.compile(r"^\d+ of \d+$"))
        expect(page.locator(".compare-table strong")).to_have_count(0)  # the same files: a tie has no best
        # Intervals and significance groups: the same files cannot be separated, so one letter.
        between = page.locator(".compare-table tr", has_text="between taught, median [95 % CI]").locator("td")
        expect(between.first).to_have_text(re.compile(r"^\d+\.\d \[\d+\.\d–\d+\.\d\] a$"))
        expect(between.last).to_have_text(re.compile(r" a$"))
        expect(page.locator(".differences")).to_contain_text("not separated (p = 1.0 Holm-adjusted")
        # Two of one arm can meet the same closed-loop trials until separated: the same files never are.
        trials = page.locator("form#sequential")
        trials.locator("input[name=batch]").fill("3")
        trials.locator("input[name=budget]").fill("6")
        trials.locator("button").click()
        page.wait_for_url("**/#/jobs/*")
        expect(page.locator("#job-detail .status")).to_have_text("succeeded", timeout=HANG_S * 1000)
        expect(page.locator("#job-detail .verdict")).to_have_text("not separated within 6 trials")
        expect(page.locator("#job-detail table.metrics tbody tr")).to_have_count(2)  # a look every 3 trials
        page.goto(f"{base}/#/models/{accepted}")  # the accepted model's report again

        # Show the model's test set in 3D: the viewer opens with it loaded.
        page.click("button.show3d")
        page.wait_for_url("**/#/3d")
        frame = page.frame_locator("#viewer")
        expect(frame.locator("canvas").first).to_be_visible()
        expect(frame.get_by_text("held-out target")).to_be_visible()
        time.sleep(3)
        page.screenshot(path=tmp_path / "view3d.png")
