"""Segments in a real browser: drag spans on three demos, ask for proposals, accept one."""

from playwright.sync_api import expect

from tests.e2e.browser import browser_page
from tests.waits import http


def on_plot(page, fraction: float) -> tuple[float, float]:
    """The screen point at ``fraction`` of the joint plot's time axis, half way up."""
    page.locator("#joints-plot svg").scroll_into_view_if_needed()  # the mouse acts on what is in view
    box = page.locator("#joints-plot svg").bounding_box()
    left, width = box["x"] + 48 * box["width"] / 640, box["width"] * (1 - 58 / 640)  # the plot's padding
    return left + fraction * width, box["y"] + box["height"] / 2


def drag(page, start: float, end: float) -> None:
    """Press at ``start`` on the joint plot and release at ``end`` (fractions of its time axis)."""
    page.mouse.move(*on_plot(page, start))
    page.mouse.down()
    page.mouse.move(*on_plot(page, (start + end) / 2), steps=4)
    page.mouse.move(*on_plot(page, end), steps=4)
    page.mouse.up()


def drag_span(page, name: str, start: float, end: float) -> None:
    """Drag a new span named ``name`` across the joint plot from ``start`` to ``end``."""
    page.select_option("#seg-name", name)
    drag(page, start, end)


def test_label_three_demos_propose_and_accept_one(live_server):
    base, _ = live_server
    with browser_page() as page:
        page.goto(f"{base}/#/demos")
        for demo_id in (1, 2, 3):
            page.locator(f'#demos tr[data-id="{demo_id}"]').click()
            expect(page.locator("#detail h2")).to_contain_text(f"Demo {demo_id} ")
            drag_span(page, "approach", 0.15, 0.6)
            drag_span(page, "grasp", 0.62, 0.9)
            expect(page.locator("#seg-list")).to_contain_text("approach")
            expect(page.locator("#seg-list")).to_contain_text("grasp")
            page.click("#labels button[type=submit]")
            expect(page.locator("#save-msg")).to_have_text("saved")

        page.click("#propose")
        expect(page.locator("#toast")).to_contain_text("proposed segments (approach → grasp)")

        page.locator('#demos tr[data-id="4"]').click()
        expect(page.locator("#proposal-list")).to_contain_text("approach")
        page.click("#proposal-accept")
        expect(page.locator("#seg-list")).to_contain_text("approach")
        expect(page.locator(".proposal")).to_have_count(0)

    demo = http.get(f"{base}/api/demos/4").json()
    assert [s["name"] for s in demo["segments"]] == ["approach", "grasp"] and demo["proposed_segments"] == []
    labelled = http.get(f"{base}/api/demos/1").json()["segments"]
    assert [s["name"] for s in labelled] == ["approach", "grasp"]


def test_an_edited_proposal_is_saved_as_edited_and_the_proposal_settled(live_server):
    base, _ = live_server
    for demo_id in (1, 2, 3):
        duration = http.get(f"{base}/api/demos/{demo_id}").json()["duration_s"]
        segments = [
            {"name": "approach", "start_s": 0.1 * duration, "end_s": 0.6 * duration},
            {"name": "grasp", "start_s": 0.62 * duration, "end_s": 0.9 * duration},
        ]
        http.patch(f"{base}/api/demos/{demo_id}", json={"segments": segments}).raise_for_status()
    http.post(f"{base}/api/demos/segment-proposals", json={"demo_ids": [5]}).raise_for_status()
    with browser_page() as page:
        page.goto(f"{base}/#/demos?demo=5")
        expect(page.locator("#proposal-list")).to_contain_text("grasp")
        page.click("#proposal-edit")
        page.locator("#joints-plot rect.span").last.dispatch_event("click")  # remove the last span
        expect(page.locator("#seg-list")).not_to_contain_text("grasp")
        page.click("#labels button[type=submit]")
        expect(page.locator("#save-msg")).to_have_text("saved")
        page.reload()
        expect(page.locator("#seg-list")).to_contain_text("approach")
        expect(page.locator(".proposal")).to_have_count(0)  # nothing left to Accept over the edit
    demo = http.get(f"{base}/api/demos/5").json()
    assert [s["name"] for s in demo["segments"]] == ["approach"] and demo["proposed_segments"] == []


def test_a_boundary_moves_by_its_edge_and_a_removed_span_comes_back_with_undo(live_server):
    base, _ = live_server
    duration = http.get(f"{base}/api/demos/5").json()["duration_s"]
    with browser_page() as page:
        page.goto(f"{base}/#/demos?demo=5")
        expect(page.locator("#detail h2")).to_contain_text("Demo 5 ")
        drag_span(page, "approach", 0.2, 0.5)
        expect(page.locator("#seg-list")).to_contain_text("approach")
        drag(page, 0.5, 0.8)  # the span's end edge, dragged on
        page.click("#joints-plot svg .span")  # a click removes it …
        expect(page.locator("#toast")).to_contain_text("removed approach")
        expect(page.locator("#seg-list")).not_to_contain_text("approach")
        page.click("#toast button")  # … and Undo brings it back
        expect(page.locator("#seg-list")).to_contain_text("approach")
        page.click("#labels button[type=submit]")
        expect(page.locator("#save-msg")).to_have_text("saved")
    (segment,) = http.get(f"{base}/api/demos/5").json()["segments"]
    assert abs(segment["start_s"] - 0.2 * duration) < 0.03 * duration
    assert abs(segment["end_s"] - 0.8 * duration) < 0.03 * duration  # moved from half way
